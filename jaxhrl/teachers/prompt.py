"""What the LLM teacher is told: the instructions, and the state room by room (the areas text is
in `areas`, how an answer is read in `answers`).

The prompt is the paper's (App. A.3) with the original code's bugs fixed (docs/design.md):
the room layout is read from the env
(any rows x cols x room size, or one room for a plain MiniGrid env) instead of a hard-coded
3x3 of "7 by 7" rooms; every door line names the room it leads to; the agent's position,
direction, the cell it stands on and the carried object are stated; the answer format is
described as valid JSON. There is **no concrete example answer**: with one, small models copy it
for every mission.

Layout for a backend's KV prefix cache: the constant instructions are the system message, the
state follows in the user message, and the mission comes last, so a new state re-evaluates only
the state and asking about the same state with a new mission costs a few tokens.
"""

from __future__ import annotations

import hashlib

import numpy as np

from jaxhrl.env import grammar

DIRECTIONS = ("east (right)", "south (down)", "west (left)", "north (up)")  # minigrid agent_dir
_COMPACT_DIRECTIONS = ("east", "south", "west", "north")
_WALL_NAMES = ("right", "bottom", "left", "top")  # minigrid's room door order (0=right, 1=down, ...)

SKILL_LINES = (
    "Skill 0: Go to an object. Goal: \"go to the [color] [type]\".",
    "Skill 1: Open a closed door. Goal: \"open the [color] door\".",
    "Skill 2: Pick up an object (the agent carries at most one). Goal: \"pick up the [color] [type]\".",
    "Skill 3: Unlock a locked door (the agent must carry the key of its color). "
    "Goal: \"unlock the [color] door\".",
)
VOCAB_LINE = f"[color] is one of {', '.join(grammar.COLORS)}. [type] is one of {', '.join(grammar.TYPES)}."
# Described, not exemplified (see the module docstring); goal first because the goal then
# decides the skill, which is what made small models follow the mission.
ANSWER_LINE = ('Answer with one JSON object and nothing else. Its first key, "goal", is the goal text '
                'in the format of one skill; its second key, "skill", is that skill\'s number.')
QUESTION = ("Based on the current state, which skill should the agent use first, and what is the "
             "short-term goal for that skill (most likely different from the long-term mission)?")


def system_prompt(compact: bool = False) -> str:
    """The constant instructions (identical for every state, so a backend can cache them)."""
    intro = ("You plan for an agent in a BabyAI (MiniGrid) grid world of rooms connected by doors. "
             "You have the following skills and their allowed goal grammar:")
    if compact:
        intro = "You plan for an agent in a BabyAI grid world of rooms joined by doors. Skills:"
    return "\n".join((intro, *SKILL_LINES, VOCAB_LINE, QUESTION, ANSWER_LINE))


def user_prompt(state: str, mission: str) -> str:
    """The per-state message: the state, then the mission last (see the module docstring)."""
    return f"{state}\nYour mission is: {mission}."


def messages(env, compact: bool = False) -> tuple[str, str]:
    """(system, user) for this env state."""
    env = env.unwrapped
    return system_prompt(compact), user_prompt(state_text(env, compact), env.mission)


def key_of(state: str, mission: str) -> int:
    """Stable int64 cache key of what the teacher sees: the first 8 bytes of sha256."""
    digest = hashlib.sha256(f"{state}\0{mission}".encode()).digest()
    return int(np.frombuffer(digest[:8], np.int64)[0])


# ---------------------------------------------------------------- state to text


def _rooms(env):
    """[(row, col, x0, y0, x1, y1)]: each room's wall rectangle (inclusive), row-major.

    A RoomGrid level shares walls between neighbours (stride room_size - 1); any other env is one
    room spanning the grid."""
    if hasattr(env, "room_grid") and hasattr(env, "num_rows"):
        out = []
        for r in range(env.num_rows):
            for c in range(env.num_cols):
                room = env.room_grid[r][c]  # room_grid is indexed [row][col]
                (x0, y0), (w, h) = room.top, room.size
                out.append((r, c, x0, y0, x0 + w - 1, y0 + h - 1))
        return out
    return [(0, 0, 0, 0, env.width - 1, env.height - 1)]


def _door_state(door) -> str:
    return "locked" if door.is_locked else ("open" if door.is_open else "closed")


def describe(obj) -> str:
    if obj.type == "door":
        return f"{_door_state(obj)} {obj.color} door"
    return f"{obj.color} {obj.type}"


def _a(phrase: str) -> str:
    return ("an " if phrase[0] in "aeiou" else "a ") + phrase


def _room_of(rooms, x, y):
    """The room whose interior holds cell (x, y), or None (a wall or doorway cell)."""
    for room in rooms:
        _, _, x0, y0, x1, y1 = room
        if x0 < x < x1 and y0 < y < y1:
            return room
    return None


def _wall_doors(env, rooms, room):
    """[(wall index, door, neighbour (row, col) or None)] on this room's four walls."""
    r, c, x0, y0, x1, y1 = room
    cells = ([(x1, y, 0) for y in range(y0 + 1, y1)] + [(x, y1, 1) for x in range(x0 + 1, x1)]
             + [(x0, y, 2) for y in range(y0 + 1, y1)] + [(x, y0, 3) for x in range(x0 + 1, x1)])
    out = []
    for x, y, wall in cells:
        cell = env.grid.get(x, y)
        if cell is not None and cell.type == "door":
            dx, dy = ((1, 0), (0, 1), (-1, 0), (0, -1))[wall]
            neighbour = _room_of(rooms, x + dx, y + dy)
            out.append((wall, cell, neighbour[:2] if neighbour else None))
    return out


def _room_contents(env, room):
    """[(row in room, col in room, object)] of the interior, read from the grid (room.objs is
    stale once objects are picked up and dropped). Walls inside a plain MiniGrid env are left out."""
    _, _, x0, y0, x1, y1 = room
    out = []
    for y in range(y0 + 1, y1):
        for x in range(x0 + 1, x1):
            cell = env.grid.get(x, y)
            if cell is not None and cell.type != "wall":
                out.append((y - y0, x - x0, cell))
    return out


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _layout_line(env, rooms, compact: bool) -> str:
    _, _, x0, y0, x1, y1 = rooms[0]
    w, h = x1 - x0 - 1, y1 - y0 - 1
    rows = 1 + max(r for r, *_ in rooms)
    cols = len(rooms) // rows
    if compact:
        layout = "1 room" if len(rooms) == 1 else f"{len(rooms)} rooms ({rows}x{cols}, (row,col))"
        return f"{layout} of {h}x{w} cells; cells (row,col) from 1 at a room's top-left."
    if len(rooms) == 1:
        layout = f"There is one room of {h} by {w} floor cells."
    else:
        layout = (f"There are {len(rooms)} rooms in {_plural(rows, 'row')} and {_plural(cols, 'column')}, "
                  f"each with {h} by {w} floor cells. Room (0, 0) is the top-left room.")
    return layout + " Positions are (row, column) inside a room, counted from 1 at its top-left corner."


def state_text(env, compact: bool = False) -> str:
    """The state part of the prompt (no mission): layout, each room's doors and objects, agent."""
    env = env.unwrapped
    rooms = _rooms(env)
    lines = [_layout_line(env, rooms, compact)]
    for room in rooms:
        r, c = room[:2]
        doors = _wall_doors(env, rooms, room)
        objects = _room_contents(env, room)
        if compact:
            door_txt = ", ".join(f"{d.color} {_door_state(d)}" + (f"->({n[0]},{n[1]})" if n else "")
                                 for _, d, n in doors)
            obj_txt = ", ".join(f"{describe(o)} ({i},{j})" for i, j, o in objects)
            lines.append(f"Room ({r},{c}): doors: {door_txt or 'none'}; objects: {obj_txt or 'none'}")
            continue
        lines.append(f"Room ({r}, {c}):")
        for wall, door, neighbour in doors:
            to = f" leads to room ({neighbour[0]}, {neighbour[1]})" if neighbour else ""
            lines.append(f"  {_a(describe(door)).capitalize()} on the {_WALL_NAMES[wall]} wall{to}.")
        lines += [f"  {_a(describe(o)).capitalize()} at row {i}, column {j}." for i, j, o in objects]
        if not doors and not objects:
            lines.append("  Nothing.")
    lines.append(_agent_line(env, rooms, compact))
    return "\n".join(lines)


def _agent_line(env, rooms, compact: bool) -> str:
    x, y = (int(v) for v in env.agent_pos)
    carrying = describe(env.carrying) if env.carrying is not None else None
    under = env.grid.get(x, y)
    room = _room_of(rooms, x, y)
    if room is not None:
        _, _, x0, y0, *_ = room
        where = (f"room ({room[0]},{room[1]}) at ({y - y0},{x - x0})" if compact else
                 f"in room ({room[0]}, {room[1]}) at row {y - y0}, column {x - x0}")
    else:  # standing in a doorway: name the rooms on both sides
        sides = [_room_of(rooms, x + dx, y + dy) for dx, dy in ((1, 0), (0, 1), (-1, 0), (0, -1))]
        between = " and ".join(sorted({f"({s[0]}, {s[1]})" for s in sides if s is not None}))
        where = f"in a doorway between rooms {between}"
    if compact:
        text = f"Agent: {where}, facing {_COMPACT_DIRECTIONS[env.agent_dir]}, carrying {carrying or 'nothing'}"
        return text + (f", on {describe(under)}." if under is not None else ".")
    text = f"The agent is {where}, facing {DIRECTIONS[env.agent_dir]}"
    if under is not None:
        text += f", standing on {_a(describe(under))}"
    return text + (f". It is carrying {_a(carrying)}." if carrying else ". It is carrying nothing.")
