"""Which cells the agent can walk to, and which grammar goals are achievable from a state.

One flood fill (`region`) serves every caller; they differ only in what counts as passable:
the achievable goals (closed doors are openable, a locked door needs its key in hand, objects
can be carried out of the way), the bot's known region (only walls and locked doors block), and
the fast level generator's reachability check (every door is passable). Used by the
commanded-goal benchmark, the bot oracle and expert, and the far levels (goals posed as the
planner poses them).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from jaxhrl.env import grammar

_FOUR_NEIGHBOURS = ndimage.generate_binary_structure(2, 1)


def region(passable: np.ndarray, start) -> np.ndarray:
    """[W, H] bool: the cells 4-connected to ``start`` through ``passable`` cells (start included)."""
    x, y = start
    out = np.zeros_like(passable, dtype=bool)
    out[x, y] = True
    if passable[x, y]:
        labels, _ = ndimage.label(passable, structure=_FOUR_NEIGHBOURS)
        out |= labels == labels[x, y]
    return out


def with_border(cells: np.ndarray) -> np.ndarray:
    """``cells`` plus their 4-neighbours: the blocked cells next to a region are reached, not crossed."""
    return cells | ndimage.binary_dilation(cells, structure=_FOUR_NEIGHBOURS)


def cell_types(grid) -> list:
    """The type of every cell in minigrid's row-major order (None: empty)."""
    return [None if c is None else c.type for c in grid.grid]


def as_wh(flat, grid) -> np.ndarray:
    """A row-major per-cell list as a [W, H] array."""
    return np.array(flat).reshape(grid.height, grid.width).T


MOVABLE = ("ball", "box", "key")  # picked up and set down elsewhere, as UnblockPickup's blockers must be


def _walkable(cell, carrying) -> bool:
    if cell is None or cell.type in ("goal", "floor") or cell.type in MOVABLE:
        return True
    if cell.type == "door":
        return not cell.is_locked or _holds_key(carrying, cell.color)
    return False


def _holds_key(carrying, color) -> bool:
    return carrying is not None and carrying.type == "key" and carrying.color == color


def reachable_cells(env) -> set:
    """Cells the agent can walk to (closed doors count as openable, locked ones need the key, an
    object in the way can be moved)."""
    env = env.unwrapped
    walkable = as_wh([_walkable(c, env.carrying) for c in env.grid.grid], env.grid)
    walkable[tuple(env.agent_pos)] = True
    return {(int(i), int(j)) for i, j in np.argwhere(region(walkable, env.agent_pos))}


def known_region(env) -> np.ndarray:
    """[W, H] bool: cells the agent can reach without passing a locked door (objects count as
    movable blockers), plus the walls, doors and objects around them."""
    env = env.unwrapped
    grid = env.grid
    passable = as_wh([c is None or not (c.type == "wall" or (c.type == "door" and c.is_locked))
                      for c in grid.grid], grid)
    return with_border(region(passable, env.agent_pos))


def achievable_goals(env, skill: str) -> list[int]:
    """Choice indices of ``skill`` achievable from ``env``'s state (duplicates removed)."""
    env = env.unwrapped
    cells = reachable_cells(env)

    def next_to_reach(x, y):
        return any((x + dx, y + dy) in cells for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)))

    objects, doors = [], []
    for j in range(env.height):
        for i in range(env.width):
            cell = env.grid.get(i, j)
            if cell is None or not next_to_reach(i, j):
                continue
            if cell.type in grammar.TYPES and cell.color in grammar.COLORS:
                objects.append(cell)
            elif cell.type == "door" and cell.color in grammar.COLORS:
                doors.append(cell)
    keys = {o.color for o in objects if o.type == "key"}
    if env.carrying is not None and env.carrying.type == "key":
        keys.add(env.carrying.color)
    if skill in ("goto", "pickup"):
        goals = {grammar.index(skill, o.color, o.type) for o in objects}
    elif skill == "open":
        goals = {grammar.index("open", d.color, "door") for d in doors if not d.is_open and not d.is_locked}
    else:
        goals = {grammar.index("unlock", d.color, "door") for d in doors if d.is_locked and d.color in keys}
    return sorted(goals)
