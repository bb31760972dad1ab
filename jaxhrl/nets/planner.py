"""The planner's Q-network: full grid (any size) + mission -> 48 Q-values.

Every cell's six ids (object, colour, state, agent direction, carried object and colour) are
embedded and summed, the mission's encoding modulates them (FiLM, so that "is this the object
the mission names" is computed per cell), a per-cell layer (and optional 3x3 convolutions) follow,
and max + mean pooling over cells make the result independent of the grid's size.

Small on purpose: the update runs three passes (s online, s' online and target) over a batch of
grids of 22x22 cells; with 64 grids, 3x3 convolutions of 32 and 64 channels cost 243 ms per
update here, and a per-cell layer of 64 after 32-wide embeddings 77 ms; 32 grids with 16 and 32
take 18 ms (all measured with the other core busy). What the choices depend on (which doors are locked, which keys
exist, what is carried, where the mission's object is) is per-cell information that pooling keeps.
"""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxhrl.env import grammar, vocab

# Id ranges of the six full-grid channels (`envs.full_grid`).
CHANNEL_SIZES = (11, 6, 3, 5, 11, 6)


@dataclasses.dataclass(frozen=True)
class PlannerNetConfig:
    embed: int = 16
    """Width of each cell's embedding (of its six ids together)."""
    cell: int = 32
    """Units of the per-cell layer after the mission's FiLM."""
    conv: tuple[int, ...] = ()
    """Channels of optional 3x3 convolutions (SAME padding) after the per-cell layer."""
    goal: int = 128
    """Width of the mission encoding."""
    word_embed: int = 32
    hidden: int = 256
    """Units of the two hidden layers of the Q head."""


class MissionEncoder(nn.Module):
    """Mission tokens [B, L] -> [B, goal]: word + position embeddings, masked mean and max, a
    Dense. Order-aware enough for BabyAI missions, and without the GRU's sequential scan, which
    cost 4 of 12 ms of a 64-grid forward pass here (XLA:CPU pays per scan step)."""

    cfg: PlannerNetConfig

    @nn.compact
    def __call__(self, tokens, mask):
        e = self.cfg.word_embed
        words = nn.Embed(vocab.VOCAB_SIZE, e)(tokens) + nn.Embed(vocab.MAX_MISSION_LEN, e)(
            jnp.arange(tokens.shape[1]))[None]
        m = mask[..., None]
        mean = (words * m).sum(1) / jnp.maximum(m.sum(1), 1)
        top = jnp.where(m, words, -1e9).max(1)
        return nn.relu(nn.Dense(self.cfg.goal)(jnp.concatenate([mean, top], -1)))


class PlannerNet(nn.Module):
    cfg: PlannerNetConfig = PlannerNetConfig()

    @nn.compact
    def __call__(self, grid, tokens, mask):  # [B, W, H, 6] uint8, [B, L], [B, L] -> [B, 48]
        grid = grid.astype(jnp.int32)
        # One-hot ids into a Dense = a sum of per-id embeddings, without the gather/scatter that
        # made embeddings' backward pass slow on XLA:CPU (see networks.NetworkConfig.id_embed).
        onehot = jnp.concatenate([jax.nn.one_hot(grid[..., c], n) for c, n in enumerate(CHANNEL_SIZES)], -1)
        x = nn.Dense(self.cfg.embed, name="embed")(onehot)
        goal = MissionEncoder(self.cfg)(tokens, mask)
        film = nn.Dense(2 * self.cfg.embed, name="film")(goal)[:, None, None]
        x = nn.relu(x * (1.0 + film[..., : self.cfg.embed]) + film[..., self.cfg.embed:])
        x = nn.relu(nn.Dense(self.cfg.cell, name="cell")(x))
        for features in self.cfg.conv:
            x = nn.relu(nn.Conv(features, (3, 3), padding="SAME")(x))
        pooled = jnp.concatenate([x.max(axis=(1, 2)), x.mean(axis=(1, 2)), goal], axis=-1)
        h = nn.relu(nn.Dense(self.cfg.hidden)(pooled))
        h = nn.relu(nn.Dense(self.cfg.hidden)(h))
        return nn.Dense(grammar.NUM_CHOICES)(h)
