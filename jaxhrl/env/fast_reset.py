"""Cheaper BabyAI resets that generate exactly the same levels.

A BabyAI reset spends much of its time in ``RoomGridLevel.check_objs_reachable``: a pure-Python
flood fill run on every rejection-sampling attempt. `check_objs_reachable` below computes the same answer with `reachability.region`'s vectorised
flood fill. It
draws no random numbers, so installing it changes no level (a test checks levels seed by seed).
"""

from __future__ import annotations

import numpy as np
from minigrid.envs.babyai.core.roomgrid_level import RejectSampling, RoomGridLevel

from jaxhrl.env import reachability

_EMPTY_CODE = (1, 0, 0)


def encode_grid(grid) -> np.ndarray:
    """``grid.encode()`` [W, H, 3] without its per-cell numpy writes (same values)."""
    codes = np.array([_EMPTY_CODE if c is None else c.encode() for c in grid.grid], np.uint8)
    return codes.reshape(grid.height, grid.width, 3).transpose(1, 0, 2)


def check_objs_reachable(self, raise_exc: bool = True):
    """Same contract as RoomGridLevel.check_objs_reachable (doors, even locked, are passable)."""
    grid = self.grid
    kinds = reachability.cell_types(grid)
    passable = reachability.as_wh([k is None or k == "door" for k in kinds], grid)
    objects = reachability.as_wh([k is not None and k != "wall" for k in kinds], grid)
    reached = reachability.region(passable, self.agent_pos)
    if passable[tuple(self.agent_pos)]:
        # Like minigrid's flood fill: blocked cells next to the region are reached, just not crossed.
        reached = reachability.with_border(reached)
    unreachable = objects & ~reached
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
