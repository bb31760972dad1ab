"""Vectorised (numpy) egocentric views and full grids, bit-identical to minigrid's own code.

minigrid builds every observation in pure Python (``Grid.slice``, ``rotate_left``,
``process_vis``, ``encode``): most of a step. Here each env's grid is kept as an encoded,
wall-padded numpy array, refreshed only where a step can change it (the cell in front of the
agent after pickup, drop or toggle) and re-encoded on reset. A batch of views is then one
fancy-indexing gather plus a row-by-row visibility sweep over all envs at once.
"""

from __future__ import annotations

import logging

import numpy as np
from minigrid.core.constants import COLOR_TO_IDX, DIR_TO_VEC, OBJECT_TO_IDX
from minigrid.envs.babyai.core.roomgrid_level import RoomGridLevel
from minigrid.minigrid_env import MiniGridEnv

from jaxhrl.env import fast_reset

log = logging.getLogger("jaxhrl")

WALL = np.array([OBJECT_TO_IDX["wall"], COLOR_TO_IDX["grey"], 0], np.uint8)  # what Grid.slice pads with
EMPTY = np.array([OBJECT_TO_IDX["empty"], 0, 0], np.uint8)  # how Grid.encode writes a visible None
DOOR_OPEN = 0
# Actions that can change a cell (always the one in front of the agent): pickup, drop, toggle.
GRID_CHANGING_ACTIONS = (3, 4, 5)
# Step/observation code the cache knows: envs whose classes override anything else fall back.
_KNOWN_STEPS = {MiniGridEnv.step, RoomGridLevel.step}
_warned: set[str] = set()


def supports(env) -> bool:
    """True when ``env``'s grid only changes the way MiniGridEnv.step changes it."""
    cls = type(env.unwrapped)
    return cls.step in _KNOWN_STEPS and cls.gen_obs_grid is MiniGridEnv.gen_obs_grid


def warn_fallback(env_id: str) -> None:
    if env_id not in _warned:
        _warned.add(env_id)
        log.warning("fast observations do not support %s; using minigrid's own code", env_id)


def view_offsets(view: int) -> np.ndarray:
    """[4, 2, V, V] world offsets (dx, dy) of view cell (u, v) for each agent direction.

    In minigrid's view the agent sits at (V // 2, V - 1) looking towards v = 0, with u growing
    to its right; the world offset is (u - V // 2) * right + (V - 1 - v) * forward.
    """
    u, v = np.meshgrid(np.arange(view), np.arange(view), indexing="ij")
    out = np.zeros((4, 2, view, view), np.int64)
    for d in range(4):
        fx, fy = DIR_TO_VEC[d]
        rx, ry = -fy, fx  # forward rotated clockwise: the agent's right
        out[d, 0] = (u - view // 2) * rx + (view - 1 - v) * fx
        out[d, 1] = (u - view // 2) * ry + (view - 1 - v) * fy
    return out


def _sweep(seen: np.ndarray, transparent: np.ndarray) -> np.ndarray:
    """One left-to-right pass of process_vis over rows [N, W]: m[i] = m0[i] | (m[i-1] & t[i-1]).

    Closed form: i is seen iff the last initially seen cell k <= i has no opaque cell in [k, i-1].
    """
    n, w = seen.shape
    idx = np.arange(w)
    last_seen = np.maximum.accumulate(np.where(seen, idx, -1), axis=1)
    last_opaque = np.maximum.accumulate(np.where(transparent, -1, idx), axis=1)
    last_opaque_before = np.concatenate([np.full((n, 1), -1), last_opaque[:, :-1]], axis=1)
    return (last_seen >= 0) & (last_opaque_before < last_seen)


def visibility(transparent: np.ndarray) -> np.ndarray:
    """minigrid's ``Grid.process_vis`` for a batch of views [N, V, V] (indexed [i, j]) -> mask.

    The agent is at (V // 2, V - 1). Rows are swept from the agent's row away from it; within a
    row, a left-to-right then a right-to-left pass, each also revealing the next row's cells
    above and beside every seen transparent cell. The passes' ranges (LR over i <= W-2, RL over
    i >= 1) are minigrid's, which makes the upward propagation slightly asymmetric.
    """
    n, w, h = transparent.shape
    mask = np.zeros((n, w, h), bool)
    row = np.zeros((n, w), bool)
    row[:, w // 2] = True
    for j in range(h - 1, -1, -1):
        t = transparent[:, :, j]
        left_right = _sweep(row, t)
        both = _sweep(left_right[:, ::-1], t[:, ::-1])[:, ::-1]
        mask[:, :, j] = both
        if j > 0:
            lr = left_right[:, :-1] & t[:, :-1]  # cells the LR pass processed while seen
            rl = both[:, 1:] & t[:, 1:]  # cells the RL pass processed while seen
            row = np.zeros((n, w), bool)
            row[:, 1:] |= lr
            row[:, :-1] |= lr
            row[:, :-1] |= rl
            row[:, 1:] |= rl
    return mask


def encode_cell(obj) -> np.ndarray:
    return EMPTY if obj is None else np.asarray(obj.encode(), np.uint8)


class GridCache:
    """Encoded, wall-padded grids of a batch of envs, and their egocentric views."""

    def __init__(self, envs, view: int):
        self.envs = [e.unwrapped for e in envs]
        self.view = view
        self.offsets = view_offsets(view)
        self.grids = np.zeros((len(envs), 1, 1, 3), np.uint8)
        # What each env's agent saw in its latest view: world (x, y) of every view cell [N, V, V]
        # and minigrid's visibility mask (read by bot_expert instead of the bot's slow gen_obs_grid).
        self.seen_x = np.zeros((len(envs), view, view), np.int64)
        self.seen_y = np.zeros((len(envs), view, view), np.int64)
        self.seen_mask = np.zeros((len(envs), view, view), bool)

    def reset(self, i: int) -> None:
        """Re-encode env i's whole grid (after a reset made a new level)."""
        env = self.envs[i]
        pad = self.view
        shape = (env.width + 2 * pad, env.height + 2 * pad)
        if shape[0] > self.grids.shape[1] or shape[1] > self.grids.shape[2]:
            size = (max(shape[0], self.grids.shape[1]), max(shape[1], self.grids.shape[2]))
            grown = np.empty((len(self.envs), *size, 3), np.uint8)
            grown[:] = WALL
            grown[:, : self.grids.shape[1], : self.grids.shape[2]] = self.grids
            self.grids = grown
        self.grids[i] = WALL
        self.grids[i, pad : pad + env.width, pad : pad + env.height] = fast_reset.encode_grid(env.grid)

    def refresh_front(self, i: int) -> None:
        """Re-encode the cell in front of env i's agent (the only one pickup/drop/toggle change)."""
        env = self.envs[i]
        x, y = env.front_pos
        if 0 <= x < env.width and 0 <= y < env.height:
            self.grids[i, x + self.view, y + self.view] = encode_cell(env.grid.get(x, y))

    def full_grid(self, i: int) -> np.ndarray:
        """env i's ``grid.encode()`` [W, H, 3] from the cache."""
        env, pad = self.envs[i], self.view
        return self.grids[i, pad : pad + env.width, pad : pad + env.height].copy()

    def seen_cells(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """World (xs, ys) of the cells env i's agent sees now (inside the grid)."""
        env, m = self.envs[i], self.seen_mask[i]
        xs, ys = self.seen_x[i][m], self.seen_y[i][m]
        inside = (xs >= 0) & (xs < env.width) & (ys >= 0) & (ys < env.height)
        return xs[inside], ys[inside]

    def views(self, index=None) -> np.ndarray:
        """Egocentric views [len(index), V, V, 3] uint8, equal to ``grid.encode(vis_mask)``."""
        index = np.arange(len(self.envs)) if index is None else np.asarray(index)
        envs = [self.envs[i] for i in index]
        pos = np.array([e.agent_pos for e in envs], np.int64).reshape(-1, 2)
        dirs = np.array([e.agent_dir for e in envs], np.int64)
        off = self.offsets[dirs]  # [B, 2, V, V]
        x = pos[:, 0, None, None] + off[:, 0] + self.view
        y = pos[:, 1, None, None] + off[:, 1] + self.view
        cells = self.grids[index[:, None, None], x, y]  # [B, V, V, 3]
        obj, state = cells[..., 0], cells[..., 2]
        opaque = (obj == OBJECT_TO_IDX["wall"]) | ((obj == OBJECT_TO_IDX["door"]) & (state != DOOR_OPEN))
        see_all = np.array([e.see_through_walls for e in envs])
        mask = visibility(~opaque)
        mask[see_all] = True
        self.seen_x[index], self.seen_y[index], self.seen_mask[index] = x - self.view, y - self.view, mask
        image = np.where(mask[..., None], cells, 0).astype(np.uint8)
        agent_u, agent_v = self.view // 2, self.view - 1
        for b, env in enumerate(envs):  # the agent sees what it carries in its own cell
            image[b, agent_u, agent_v] = encode_cell(env.carrying)
        return image
