"""Cheaper BabyAI resets that generate exactly the same levels.

A GoToImpUnlock reset costs about as much as 20 steps, and 40% of it is
``RoomGridLevel.check_objs_reachable``: a pure-Python flood fill run on every rejection-sampling
attempt. `check_objs_reachable` below computes the same answer with ``scipy.ndimage.label``. It
draws no random numbers, so installing it changes no level (a test checks levels seed by seed).
"""

from __future__ import annotations

import numpy as np
from minigrid.envs.babyai.core.roomgrid_level import RejectSampling, RoomGridLevel
from scipy import ndimage

_FOUR_NEIGHBOURS = ndimage.generate_binary_structure(2, 1)
_EMPTY_CODE = (1, 0, 0)


def encode_grid(grid) -> np.ndarray:
    """``grid.encode()`` [W, H, 3] without its per-cell numpy writes (same values)."""
    codes = np.array([_EMPTY_CODE if c is None else c.encode() for c in grid.grid], np.uint8)
    return codes.reshape(grid.height, grid.width, 3).transpose(1, 0, 2)


def check_objs_reachable(self, raise_exc: bool = True):
    """Same contract as RoomGridLevel.check_objs_reachable (doors, even locked, are passable)."""
    grid = self.grid
    kinds = [None if c is None else c.type for c in grid.grid]
    passable = np.array([k is None or k == "door" for k in kinds]).reshape(grid.height, grid.width).T
    objects = np.array([k is not None and k != "wall" for k in kinds]).reshape(grid.height, grid.width).T
    ax, ay = self.agent_pos
    reachable = np.zeros_like(passable)
    reachable[ax, ay] = True
    if passable[ax, ay]:
        labels, _ = ndimage.label(passable, structure=_FOUR_NEIGHBOURS)
        region = labels == labels[ax, ay]
        # Like the flood fill: blocked cells next to the region are reached, just not crossed.
        reachable |= ndimage.binary_dilation(region, structure=_FOUR_NEIGHBOURS)
    unreachable = objects & ~reachable
    if unreachable.any():
        if not raise_exc:
            return False
        i, j = np.argwhere(unreachable)[0]  # minigrid scans i-major too: same first cell
        raise RejectSampling(f"unreachable object at {(int(i), int(j))}")
    return True


def install(env) -> None:
    """Use the fast reachability check on this env instance (BabyAI levels only)."""
    env = env.unwrapped
    if isinstance(env, RoomGridLevel):
        env.check_objs_reachable = check_objs_reachable.__get__(env)
