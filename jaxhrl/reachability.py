"""Which cells the agent can walk to, and which grammar goals are achievable from a state.

Closed doors count as openable; a locked door is passable only with its key in hand. Used by the
commanded-goal benchmark, the bot oracle, and the far levels (goals posed as the planner poses them).
"""

from __future__ import annotations

import collections

from jaxhrl import grammar


def _passable(cell, carrying) -> bool:
    if cell is None or cell.type in ("goal", "floor"):
        return True
    if cell.type == "door":
        return not cell.is_locked or _holds_key(carrying, cell.color)
    return False


def _holds_key(carrying, color) -> bool:
    return carrying is not None and carrying.type == "key" and carrying.color == color


def reachable_cells(env) -> set:
    """Cells the agent can walk to (closed doors count as openable, locked ones need the key)."""
    env = env.unwrapped
    start = tuple(env.agent_pos)
    seen, queue = {start}, collections.deque([start])
    while queue:
        x, y = queue.popleft()
        for nx, ny in ((x + 1, y), (x - 1, y), (x, y + 1), (x, y - 1)):
            if (nx, ny) in seen or not (0 <= nx < env.width and 0 <= ny < env.height):
                continue
            if _passable(env.grid.get(nx, ny), env.carrying):
                seen.add((nx, ny))
                queue.append((nx, ny))
    return seen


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
