"""The skill networks' shared pieces: their configuration, minigrid's id ranges, and convolutions
written for XLA:CPU.

2x2 (and 3x3) convolutions are "shifted slices, concatenated, then Dense" (`Conv2x2`): XLA:CPU
convolutions inside ``lax.scan`` (the PPO epochs and minibatches) are 5-35x slower than outside
it; the patch form is numerically the same convolution and fast in and out of loops.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import flax.linen as nn
import jax.numpy as jnp

NUM_ACTIONS = 7  # left, right, forward, pickup, drop, toggle, done
NUM_OBJECT_IDS, NUM_COLOR_IDS, NUM_STATE_IDS = 11, 6, 3  # minigrid's id ranges


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    id_embed: int = 0
    """Embedding width of each of the object, colour and state ids (concatenated: 3x), or 0:
    one-hot ids (20 channels) straight into the first conv (the default: faster here, and an
    embedding followed by a linear conv is a low-rank case of it; docs/design.md)."""
    conv: tuple[int, ...] = (16, 32, 64)
    """Channels of the three 2x2 convs (max-pool 2 after the first), as in BabyAI's basic model."""
    memory: int = 128
    """LSTM units (the original used the image size, 576 at 11x11: ~7x the LSTM FLOPs); 0: no
    memory, the heads read the image features (for a policy that sees the whole grid)."""
    word_embed: int = 32
    """Word embedding width of the goal encoder."""
    goal: int = 128
    """Goal GRU units."""
    head: int = 64
    """Hidden units of the actor and critic heads."""
    film: bool = False
    """basic: also condition the image features on the goal before the memory (FiLM: per-channel
    scale and shift of the last conv's output from the goal embedding, as BabyAI's own models do).
    Off: rl-starter-files' / the paper's basic model, where the goal only meets the LSTM's output."""
    arch: Literal["basic", "bow_film", "grid"] = "basic"
    """basic: the paper's image encoder (2x2 convs over one-hot ids, --net.conv). bow_film: BabyAI
    1.1's: a learned embedding per cell attribute summed per cell (bag of words), a 3x3 conv, then
    --net.film-blocks residual 3x3-conv blocks FiLM-conditioned on the goal, no pooling before
    them, one 2x2 max-pool after; then the same LSTM memory and heads. grid: for the whole grid
    (`envs.grid_image`): see `GridEncoder`."""
    channels: int = 32
    """bow_film: width of the cell embedding and of every 3x3 conv."""
    film_blocks: int = 2
    """bow_film: residual FiLM blocks."""
    window: int = 5
    """grid: radius of the egocentric window read beside the whole grid (side 2 * window + 1)."""
    plan_steps: int = 0
    """grid: relaxations of the learned route planner (`route_planner`; about the longest route
    it can follow, in cells), or 0: none (the shipped skills)."""
    plan_grad_steps: int = 8
    """grid: relaxations the planner's gradient goes through (the last ones; `route_planner.relax`)."""
    plan_channels: int = 4
    """grid: distance maps the route planner learns (e.g. to the key and to the door)."""
    plan_radius: int = 2
    """grid: radius of the egocentric window in which the planner's distances are read."""
    state_ids: int = NUM_STATE_IDS
    """Ids of the state channel: 3 in minigrid's encoding; the full observation (FullyObsWrapper
    style, `envs.full_image`) writes the agent's direction 0..3 there, so it needs 4."""


class Conv2x2(nn.Module):
    """VALID 2x2 convolution as shifted slices + Dense (see module docstring for why)."""

    features: int

    @nn.compact
    def __call__(self, x):  # [B, W, H, C] -> [B, W-1, H-1, features]
        patches = jnp.concatenate(
            [x[:, :-1, :-1], x[:, :-1, 1:], x[:, 1:, :-1], x[:, 1:, 1:]], axis=-1
        )
        return nn.Dense(self.features)(patches)


def max_pool2(x):
    """2x2 max-pool, stride 2, floor (drops an odd last row/column like PyTorch's MaxPool2d)."""
    b, w, h, c = x.shape
    x = x[:, : w // 2 * 2, : h // 2 * 2]
    return x.reshape(b, w // 2, 2, h // 2, 2, c).max(axis=(2, 4))


class Conv3x3(nn.Module):
    """SAME 3x3 convolution as nine shifted slices + Dense (the `Conv2x2` form, for the same reason)."""

    features: int

    @nn.compact
    def __call__(self, x):  # [B, W, H, C] -> [B, W, H, features]
        w, h = x.shape[1:3]
        padded = jnp.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
        patches = jnp.concatenate([padded[:, i:i + w, j:j + h] for i in range(3) for j in range(3)], axis=-1)
        return nn.Dense(self.features)(patches)
