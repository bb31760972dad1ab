"""The skill networks' encoders of an egocentric view: the paper's basic one and BabyAI 1.1's
bag-of-words one with FiLM blocks (`NetworkConfig.arch`)."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxhrl.nets.layers import NUM_COLOR_IDS, NUM_OBJECT_IDS, Conv2x2, Conv3x3, NetworkConfig, max_pool2


class ImageEncoder(nn.Module):
    """uint8 ids [B, V, V, 3] -> features [B, F]; the ids are embedded, not fed as numbers."""

    cfg: NetworkConfig

    @nn.compact
    def __call__(self, image, goal=None):
        """``goal`` [B, G]: FiLM-modulates the last conv's channels (only with cfg.film)."""
        image = image.astype(jnp.int32)
        e = self.cfg.id_embed
        sizes = {"object": NUM_OBJECT_IDS, "color": NUM_COLOR_IDS, "state": self.cfg.state_ids}
        if e:
            parts = [nn.Embed(n, e, name=name)(image[..., c]) for c, (name, n) in enumerate(sizes.items())]
        else:
            parts = [jax.nn.one_hot(image[..., c], n) for c, n in enumerate(sizes.values())]
        x = jnp.concatenate(parts, axis=-1)  # [B, V, V, 3e] or [B, V, V, 20]
        for i, features in enumerate(self.cfg.conv):
            x = Conv2x2(features)(x)
            if goal is not None and i == len(self.cfg.conv) - 1:
                scale, shift = jnp.split(nn.Dense(2 * features, name="film")(goal), 2, axis=-1)
                x = x * (1.0 + scale[:, None, None]) + shift[:, None, None]
            x = nn.relu(x)
            if i == 0:
                x = max_pool2(x)
        return x.reshape(x.shape[0], -1)


class BowFilmEncoder(nn.Module):
    """uint8 ids [B, V, V, 3] and goal [B, G] -> features [B, F] (BabyAI 1.1's encoder, see
    `NetworkConfig.arch`). The bag-of-words embedding is one Dense over the concatenated one-hot
    ids: the sum of one learned vector per attribute value, without an embedding gather (slow in
    the backward pass on XLA:CPU)."""

    cfg: NetworkConfig

    @nn.compact
    def __call__(self, image, goal):
        image = image.astype(jnp.int32)
        sizes = (NUM_OBJECT_IDS, NUM_COLOR_IDS, self.cfg.state_ids)
        onehot = jnp.concatenate([jax.nn.one_hot(image[..., c], n) for c, n in enumerate(sizes)], axis=-1)
        c = self.cfg.channels
        x = nn.relu(Conv3x3(c, name="stem")(nn.Dense(c, name="bow")(onehot)))
        for i in range(self.cfg.film_blocks):
            scale, shift = jnp.split(nn.Dense(2 * c, name=f"film_{i}")(goal), 2, axis=-1)
            y = Conv3x3(c, name=f"block_{i}")(x)
            x = x + nn.relu(y * (1.0 + scale[:, None, None]) + shift[:, None, None])  # residual FiLM
        return max_pool2(x).reshape(x.shape[0], -1)
