"""The areas state text: what the agent can reach now and what each locked door or blocking object
keeps it from (the prompt `cache.LLMConfig.state` "areas" uses), and the choices a state offers."""

from __future__ import annotations

from jaxhrl.env import grammar
from jaxhrl.teachers.prompt import ANSWER_LINE, QUESTION, SKILL_LINES, VOCAB_LINE, describe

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
    return "\n".join((intro, *SKILL_LINES, VOCAB_LINE, _AREAS_RULES, QUESTION, ANSWER_LINE))


def _names(objs) -> str:
    seen = list(dict.fromkeys(describe(o) for o in objs))
    return ", ".join(seen) if seen else "none"


def _mission_object(env, objs, in_reach) -> str | None:
    """The mission's object, if it is among ``objs`` and no copy of it is in reach (among the
    objects ``in_reach``, or carried): a mission naming "a blue box" is then met by the copy at
    hand, and the one behind a door is not the mission's."""
    mission = grammar.normalise(env.mission)
    words = mission.split()
    at_hand = {describe(o) for o in in_reach if o.type != "door"}
    if env.carrying is not None:
        at_hand.add(describe(env.carrying))
    for o in objs:
        name = describe(o)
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
            what = f"the locked {c.color} door" if c.type == "door" else f"the {describe(c)} blocking a doorway"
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
    lines.append(f"The agent carries {'the ' + describe(env.carrying) if env.carrying else 'nothing'}.")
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
