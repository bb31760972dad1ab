"""What the LLM teacher is told (state to text) and how its answer is read (text to choice).

The prompt is the paper's (App. A.3) with the original code's bugs fixed (docs/design.md):
the room layout is read from the env
(any rows x cols x room size, or one room for a plain MiniGrid env) instead of a hard-coded
3x3 of "7 by 7" rooms; every door line names the room it leads to; the agent's position,
direction, the cell it stands on and the carried object are stated; the answer format is
described as valid JSON. There is **no concrete example answer**: with one, small models copy it
for every mission (measured: 0 of 6 sensible answers with one).

Layout for a backend's KV prefix cache: the constant instructions are the system message, the
state follows in the user message, and the mission comes last, so a new state re-evaluates only
the state and asking about the same state with a new mission costs a few tokens.
"""

from __future__ import annotations

import hashlib
import json
import re

import numpy as np

from jaxhrl.env import grammar

DIRECTIONS = ("east (right)", "south (down)", "west (left)", "north (up)")  # minigrid agent_dir
_COMPACT_DIRECTIONS = ("east", "south", "west", "north")
_WALL_NAMES = ("right", "bottom", "left", "top")  # minigrid's room door order (0=right, 1=down, ...)

_SKILL_LINES = (
    "Skill 0: Go to an object. Goal: \"go to the [color] [type]\".",
    "Skill 1: Open a closed door. Goal: \"open the [color] door\".",
    "Skill 2: Pick up an object (the agent carries at most one). Goal: \"pick up the [color] [type]\".",
    "Skill 3: Unlock a locked door (the agent must carry the key of its color). "
    "Goal: \"unlock the [color] door\".",
)
_VOCAB_LINE = f"[color] is one of {', '.join(grammar.COLORS)}. [type] is one of {', '.join(grammar.TYPES)}."
# Described, not exemplified (see the module docstring); goal first because the goal then
# decides the skill, which is what made small models follow the mission.
_ANSWER_LINE = ('Answer with one JSON object and nothing else. Its first key, "goal", is the goal text '
                'in the format of one skill; its second key, "skill", is that skill\'s number.')
_QUESTION = ("Based on the current state, which skill should the agent use first, and what is the "
             "short-term goal for that skill (most likely different from the long-term mission)?")


def system_prompt(compact: bool = False) -> str:
    """The constant instructions (identical for every state, so a backend can cache them)."""
    intro = ("You plan for an agent in a BabyAI (MiniGrid) grid world of rooms connected by doors. "
             "You have the following skills and their allowed goal grammar:")
    if compact:
        intro = "You plan for an agent in a BabyAI grid world of rooms joined by doors. Skills:"
    return "\n".join((intro, *_SKILL_LINES, _VOCAB_LINE, _QUESTION, _ANSWER_LINE))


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


def _describe(obj) -> str:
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
            obj_txt = ", ".join(f"{_describe(o)} ({i},{j})" for i, j, o in objects)
            lines.append(f"Room ({r},{c}): doors: {door_txt or 'none'}; objects: {obj_txt or 'none'}")
            continue
        lines.append(f"Room ({r}, {c}):")
        for wall, door, neighbour in doors:
            to = f" leads to room ({neighbour[0]}, {neighbour[1]})" if neighbour else ""
            lines.append(f"  {_a(_describe(door)).capitalize()} on the {_WALL_NAMES[wall]} wall{to}.")
        lines += [f"  {_a(_describe(o)).capitalize()} at row {i}, column {j}." for i, j, o in objects]
        if not doors and not objects:
            lines.append("  Nothing.")
    lines.append(_agent_line(env, rooms, compact))
    return "\n".join(lines)


def _agent_line(env, rooms, compact: bool) -> str:
    x, y = (int(v) for v in env.agent_pos)
    carrying = _describe(env.carrying) if env.carrying is not None else None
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
        return text + (f", on {_describe(under)}." if under is not None else ".")
    text = f"The agent is {where}, facing {DIRECTIONS[env.agent_dir]}"
    if under is not None:
        text += f", standing on {_a(_describe(under))}"
    return text + (f". It is carrying {_a(carrying)}." if carrying else ". It is carrying nothing.")


# ---------------------------------------------------------------- text to choice

_SKILL_NUMBER = {skill: i for i, skill in enumerate(grammar.SKILLS)}
GOALS = tuple(choice.text for choice in grammar.CHOICES)
_FENCE = re.compile(r"^```(?:json)?\s*(.*?)\s*```$", re.S)
_ARTICLE = re.compile(r"\b(?:a|an)\b")


def parse_answer(text: str | None) -> int | None:
    """A teacher's answer -> choice index, or None if it is not a valid answer.

    Strict: one JSON object (a Markdown code fence around it is tolerated, chat models add one)
    whose "goal" is one of the 48 goals after case and punctuation normalisation; a "skill", if
    given, must be that goal's skill number (a mismatch means the model is confused: no label)."""
    if not isinstance(text, str):
        return None
    text = text.strip()
    fenced = _FENCE.match(text)
    try:
        answer = json.loads(fenced.group(1) if fenced else text)
    except (ValueError, RecursionError):
        return None
    if not isinstance(answer, dict) or not isinstance(answer.get("goal"), str):
        return None
    # Servers that ignore the schema often write BabyAI's own "a"/"an" for "the": the same goal.
    index = grammar.parse(_ARTICLE.sub("the", grammar.normalise(answer["goal"])))
    if index is None:
        return None
    if "skill" in answer:
        skill = answer["skill"]
        if isinstance(skill, str) and skill.strip().isdigit():
            skill = int(skill)
        if isinstance(skill, bool) or not isinstance(skill, int):
            return None
        if skill != _SKILL_NUMBER[grammar.CHOICES[index].skill]:
            return None
    return index


def answer_text(index: int) -> str:
    """The canonical answer for a choice (what the grammar generates), for tests and fakes."""
    choice = grammar.CHOICES[index]
    return json.dumps({"goal": choice.text, "skill": _SKILL_NUMBER[choice.skill]})


def _gbnf_alt(words: tuple[str, ...]) -> str:
    return " | ".join(f'"{w}"' for w in words)


# Exactly the 48 answers, goal first, as llama.cpp GBNF.
GBNF = "\n".join((
    'root ::= "{\\"goal\\": \\"" ( g0 | g1 | g2 | g3 ) "}"',
    'g0 ::= "go to the " color " " type "\\", \\"skill\\": 0"',
    'g1 ::= "open the " color " door\\", \\"skill\\": 1"',
    'g2 ::= "pick up the " color " " type "\\", \\"skill\\": 2"',
    'g3 ::= "unlock the " color " door\\", \\"skill\\": 3"',
    f"color ::= {_gbnf_alt(grammar.COLORS)}",
    f"type ::= {_gbnf_alt(grammar.TYPES)}",
))


def _schema_branch(skill: str) -> dict:
    goals = [c.text for c in grammar.CHOICES if c.skill == skill]
    return {"type": "object",
            "properties": {"goal": {"type": "string", "enum": goals},
                           "skill": {"type": "integer", "enum": [_SKILL_NUMBER[skill]]}},
            "required": ["goal", "skill"], "additionalProperties": False}


# The same 48 answers as JSON schema, for OpenAI-compatible servers. llama.cpp's server turns an
# anyOf of per-skill objects into an equally tight grammar. OpenAI's strict mode wants an object at
# the root, so it gets FLAT_SCHEMA (goal enum; the skill is checked client-side by parse_answer).
SCHEMA = {"anyOf": [_schema_branch(skill) for skill in grammar.SKILLS]}
FLAT_SCHEMA = {"type": "object",
               "properties": {"goal": {"type": "string", "enum": list(GOALS)},
                              "skill": {"type": "integer", "enum": list(range(len(grammar.SKILLS)))}},
               "required": ["goal", "skill"], "additionalProperties": False}


# ---------------------------------------------------------------- state by reachability

# The areas text says what the agent can reach now and what each locked door or blocking object
# keeps it from, instead of room by room: about a fifth of the rooms text's tokens (a label costs
# roughly its prompt's new tokens), and the relations the four skills depend on are stated
# rather than left to a 135M model to infer from coordinates. Positions are left out, so states
# that differ only in where the agent stands share one label.
_AREAS_RULES = (
    "The agent can go to or pick up a reachable object and open a reachable closed door. "
    "It carries at most one object. A locked door opens only with the key of its color in hand: "
    "to reach an object behind a locked door, first pick up the key of the door's color, then "
    "unlock the door. An object blocking a doorway must be picked up before the agent can pass.")


def areas_system_prompt() -> str:
    intro = "You plan for an agent in a BabyAI grid world of rooms joined by doors. Skills:"
    return "\n".join((intro, *_SKILL_LINES, _VOCAB_LINE, _AREAS_RULES, _QUESTION, _ANSWER_LINE))


def _names(objs) -> str:
    seen = list(dict.fromkeys(_describe(o) for o in objs))
    return ", ".join(seen) if seen else "none"


def _mission_object(env, objs, in_reach) -> str | None:
    """The mission's object, if it is among ``objs`` and no copy of it is in reach (among the
    objects ``in_reach``, or carried): a mission naming "a blue box" is then met by the copy at
    hand, and the one behind a door is not the mission's."""
    mission = grammar.normalise(env.mission)
    words = mission.split()
    at_hand = {_describe(o) for o in in_reach if o.type != "door"}
    if env.carrying is not None:
        at_hand.add(_describe(env.carrying))
    for o in objs:
        name = _describe(o)
        if o.color in words and o.type in words and name in mission and name not in at_hand:
            return name
    return None


def areas_text(env) -> str:
    """The state grouped by reachability: what lies behind each reachable locked door or blocking
    object, the rest out of reach, then the reachable objects, the carried one, the reachable doors."""
    from jaxhrl.env import reachability as reach

    env = env.unwrapped
    grid = env.grid
    walkable = reach.as_wh([reach._walkable(c, env.carrying) for c in grid.grid], grid)
    walkable[tuple(env.agent_pos)] = True
    here = reach.region(walkable, env.agent_pos)
    near = reach.with_border(here)
    things = [(i, j, grid.get(i, j)) for j in range(grid.height) for i in range(grid.width)]
    things = [(i, j, c) for i, j, c in things if c is not None and c.type in (*grammar.TYPES, "door")]
    reached = [(i, j, c) for i, j, c in things if near[i, j]]
    known = near.copy()
    lines = []
    door_cells = {(i, j) for i, j, c in things if c.type == "door"}
    for i, j, c in reached:  # what unlocking this door or moving this doorway object would add
        if c.type == "door" and not c.is_locked:
            continue
        if c.type != "door" and not any((i + dx, j + dy) in door_cells for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1))):
            continue  # only an object next to a door can block a doorway
        opened = walkable.copy()
        opened[i, j] = True
        gained = reach.with_border(reach.region(opened, env.agent_pos)) & ~known
        behind = [o for x, y, o in things if gained[x, y] and o.type != "door"]
        if behind:
            known |= gained
            what = f"the locked {c.color} door" if c.type == "door" else f"the {_describe(c)} blocking a doorway"
            lines.append(f"Behind {what}: {_names(behind)}.")
            target = _mission_object(env, behind, [c for *_, c in reached])
            if target:
                lines.append(f"The {target} of the mission is behind {what}.")
    rest = [o for x, y, o in things if not known[x, y] and o.type != "door"]
    if rest:
        lines.append(f"Out of reach: {_names(rest)}.")
    # Lines that change least often within an episode first: a backend reuses the longest
    # token prefix it has seen, so a state whose doors changed re-evaluates only the last line.
    lines.append(f"Reachable objects: {_names(c for *_, c in reached if c.type != 'door')}.")
    lines.append(f"The agent carries {'the ' + _describe(env.carrying) if env.carrying else 'nothing'}.")
    doors = [c for *_, c in reached if c.type == "door" and not c.is_open]
    lines.append(f"Reachable doors: {_names(doors)}.")
    return "\n".join(lines)


def areas_user_prompt(state: str, mission: str) -> str:
    """The mission first: it is constant over an episode, so it belongs to the reused prefix."""
    return f"Your mission is: {mission}.\n{state}"


# ---------------------------------------------------------------- which answers make sense


def present_choices(env) -> list[int]:
    """Choices naming an object or door that lies on the grid (the carried object does not; a
    door of the colour makes both its open and unlock choices present), as the planner masks."""
    env = env.unwrapped
    out = set()
    for cell in env.grid.grid:
        if cell is None or cell.color not in grammar.COLORS:
            continue
        if cell.type in grammar.TYPES:
            out |= {grammar.index("goto", cell.color, cell.type), grammar.index("pickup", cell.color, cell.type)}
        elif cell.type == "door":
            out |= {grammar.index("open", cell.color, "door"), grammar.index("unlock", cell.color, "door")}
    return sorted(out)


def candidate_choices(env, which: str = "achievable") -> list[int]:
    """The answers a scoring backend ranks: ``achievable`` (reachable now, `env.reachability`),
    ``present`` (named object on the grid) or ``all``; a wider set where the narrower is empty."""
    from jaxhrl.env.reachability import achievable_goals

    if which == "achievable":
        goals = sorted({g for skill in grammar.SKILLS for g in achievable_goals(env, skill)})
        if goals:
            return goals
    if which in ("achievable", "present"):
        goals = present_choices(env)
        if goals:
            return goals
    return list(range(grammar.NUM_CHOICES))
