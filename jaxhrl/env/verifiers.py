"""Subgoal verifiers: pure functions of a MiniGrid env's state saying a (skill, goal) is achieved.

They end options, score skills and drive the curriculum. Each looks only at the current state:

* goto:   the agent faces an object of the named colour and type (BabyAI's GoTo condition);
* pickup: the agent carries an object of the named colour and type;
* open:   the agent faces a door of the named colour and that door is open;
* unlock: as open, while the agent holds the key of that colour and no door of that colour is
          still locked (a locked door opens only with its key in hand, so this is the state right
          after unlocking it; a closed but unlocked door of the same colour, opened key in hand,
          is not the door meant, and ended options early in GoToImpUnlock, where colours repeat).
"""

from __future__ import annotations

from jaxhrl.env.grammar import CHOICES, Choice


def front_cell(env):
    """The object in the cell the agent faces (None: empty floor, or outside the grid)."""
    env = env.unwrapped
    x, y = env.front_pos
    if 0 <= x < env.width and 0 <= y < env.height:
        return env.grid.get(x, y)
    return None


def _is(obj, kind: str, color: str) -> bool:
    return obj is not None and obj.type == kind and obj.color == color


def achieved(env, choice: Choice | int) -> bool:
    """True when ``choice`` (a Choice or its index) holds in ``env``'s current state."""
    if isinstance(choice, int):
        choice = CHOICES[choice]
    env_ = env.unwrapped
    if choice.skill == "goto":
        return _is(front_cell(env_), choice.type, choice.color)
    if choice.skill == "pickup":
        return _is(env_.carrying, choice.type, choice.color)
    door = front_cell(env_)
    opened = _is(door, "door", choice.color) and door.is_open
    if choice.skill == "open":
        return opened
    return opened and _is(env_.carrying, "key", choice.color) and not _locked_door(env_, choice.color)


def _locked_door(env, color: str) -> bool:
    return any(cell is not None and cell.type == "door" and cell.color == color and cell.is_locked
               for cell in env.grid.grid)
