"""The planner's Q-network: full grid (any size) + mission -> 48 Q-values.

Every cell's six ids (object, colour, state, agent direction, carried object and colour) are
embedded and summed, two 3x3 convolutions mix neighbours, the mission's GRU encoding modulates
the last one (FiLM, so that "where is the object the mission names" can be computed per cell),
and max + mean pooling over cells make the result independent of the grid's size.
"""

from __future__ import annotations

import dataclasses

import flax.linen as nn
import jax.numpy as jnp

from jaxhrl import grammar
from jaxhrl.networks import GoalEncoder, NetworkConfig

# Id ranges of the six full-grid channels (`envs.full_grid`).
CHANNEL_SIZES = (11, 6, 3, 5, 11, 6)


@dataclasses.dataclass(frozen=True)
class PlannerNetConfig:
    embed: int = 32
    """Embedding width of each cell id (the six are summed)."""
    conv: tuple[int, ...] = (32, 64)
    """Channels of the 3x3 convolutions (SAME padding); the last is FiLM-modulated by the mission."""
    goal: int = 128
    """Mission GRU units."""
    word_embed: int = 32
    hidden: int = 256
    """Units of the two hidden layers of the Q head."""


class PlannerNet(nn.Module):
    cfg: PlannerNetConfig = PlannerNetConfig()

    @nn.compact
    def __call__(self, grid, tokens, mask):  # [B, W, H, 6] uint8, [B, L], [B, L] -> [B, 48]
        grid = grid.astype(jnp.int32)
        x = sum(nn.Embed(n, self.cfg.embed, name=f"embed{c}")(grid[..., c])
                for c, n in enumerate(CHANNEL_SIZES))
        goal = GoalEncoder(NetworkConfig(word_embed=self.cfg.word_embed, goal=self.cfg.goal))(tokens, mask)
        for i, features in enumerate(self.cfg.conv):
            x = nn.Conv(features, (3, 3), padding="SAME")(x)
            if i == len(self.cfg.conv) - 1:
                film = nn.Dense(2 * features, name="film")(goal)[:, None, None]
                x = x * (1.0 + film[..., :features]) + film[..., features:]
            x = nn.relu(x)
        pooled = jnp.concatenate([x.max(axis=(1, 2)), x.mean(axis=(1, 2)), goal], axis=-1)
        h = nn.relu(nn.Dense(self.cfg.hidden)(pooled))
        h = nn.relu(nn.Dense(self.cfg.hidden)(h))
        return nn.Dense(grammar.NUM_CHOICES)(h)
