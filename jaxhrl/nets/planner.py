"""The planner's Q-network: full grid (any size) + mission -> 48 Q-values.

Every cell's six ids (object, colour, state, agent direction, carried object and colour) are
embedded and summed, the mission's encoding modulates them (FiLM, so that "is this the object
the mission names" is computed per cell), a per-cell layer (and optional 3x3 convolutions) follow,
and max + mean pooling over cells make the result independent of the grid's size.

Small on purpose: the update runs three passes (s online, s' online and target) over a batch of
grids of 22x22 cells, and convolutions or wide per-cell layers multiply that cost on a CPU
(docs/design.md). What the choices depend on (which doors are locked, which keys
exist, what is carried, where the mission's object is) is per-cell information that pooling keeps.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX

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
    head: Literal["flat", "grounded"] = "grounded"
    """flat: one output per choice from the pooled grid. grounded: each choice's Q-value also
    reads the cells of the object or door it names (one small network shared by all choices,
    given the choice's skill), so what is learnt about "go to the red ball" carries over to
    every other goal of that skill."""
    grounded: int = 64
    """Units of the grounded head's shared per-choice layer."""


def _choice_table() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per choice: minigrid type id and colour id of what it names, and its skill's index."""
    kinds = np.array([OBJECT_TO_IDX[c.type] for c in grammar.CHOICES], np.int32)
    colors = np.array([COLOR_TO_IDX[c.color] for c in grammar.CHOICES], np.int32)
    skills = np.array([grammar.SKILLS.index(c.skill) for c in grammar.CHOICES], np.int32)
    return kinds, colors, skills


class GroundedHead(nn.Module):
    """[B, W, H, C] cell features, [B, D] global features, the grid -> [B, 48] Q-values.

    For choice k: the mean feature of the cells holding the object (or door) k names, whether
    there is one, whether the agent carries it, whether it carries a key of its colour (what
    unlocking needs), and k's skill, beside the global features, into one layer shared by all
    48 choices. Cells are matched by their ids, so the head works on any grid and any choice
    that names a present thing."""

    units: int

    @nn.compact
    def __call__(self, x, features, grid):
        kinds, colors, skills = (jnp.asarray(a) for a in _choice_table())
        # The 48 choices name 24 distinct things (e.g. "go to" and "pick up the red ball" the same
        # ball): the cells are matched and pooled once per thing (the pooling product is most
        # of the head's cost, forward and backward) and the results repeated per choice.
        things, thing_of_choice = np.unique(np.stack(_choice_table()[:2], -1), axis=0, return_inverse=True)
        thing_of_choice = thing_of_choice.reshape(-1)
        match = ((grid[..., 0:1] == things[:, 0]) & (grid[..., 1:2] == things[:, 1])).astype(x.dtype)  # [B, W, H, 24]
        count = match.sum(axis=(1, 2))[:, thing_of_choice]  # [B, 48]
        pooled = jnp.einsum("bwhk,bwhc->bkc", match, x)[:, thing_of_choice] / jnp.maximum(count, 1.0)[..., None]
        # What is carried is written at the agent's cell only (zeros elsewhere, and type 0 is
        # no object): the grid's largest carried ids are the carried object's.
        carried_type, carried_colour = grid[..., 4].max(axis=(1, 2))[:, None], grid[..., 5].max(axis=(1, 2))[:, None]
        carried = (carried_type == kinds) & (carried_colour == colors)
        key = (carried_type == OBJECT_TO_IDX["key"]) & (carried_colour == colors)
        extra = jnp.stack([count > 0, carried, key], -1).astype(x.dtype)
        skill = jnp.broadcast_to(jax.nn.one_hot(skills, len(grammar.SKILLS)), (*count.shape, len(grammar.SKILLS)))
        context = nn.relu(nn.Dense(self.units, name="context")(features))[:, None]
        per_choice = nn.Dense(self.units, name="choice")(jnp.concatenate([pooled, extra, skill], -1))
        return nn.Dense(1, name="q")(nn.relu(per_choice + context))[..., 0]


class MissionEncoder(nn.Module):
    """Mission tokens [B, L] -> [B, goal]: word + position embeddings, masked mean and max, a
    Dense. Order-aware enough for BabyAI missions, and without a GRU's sequential scan, which
    XLA:CPU pays for per step."""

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
        q = nn.Dense(grammar.NUM_CHOICES)(h)
        if self.cfg.head == "grounded":
            q = q + GroundedHead(self.cfg.grounded)(x, h, grid)
        return q
