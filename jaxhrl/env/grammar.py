"""The one goal grammar shared by skills, planner, LLM prompt and parser: 48 (skill, goal) choices.

Index order (fixed; the planner's Q-values, replay buffers and checkpoints depend on it), with
colour i in COLORS (minigrid's colour order) and type j in TYPES:

    0..17   go to the {color} {type}      index = i + 6 j
    18..23  open the {color} door         index = 18 + i
    24..41  pick up the {color} {type}    index = 24 + i + 6 j
    42..47  unlock the {color} door       index = 42 + i
"""

from __future__ import annotations

import re
from typing import NamedTuple

SKILLS = ("goto", "open", "pickup", "unlock")
COLORS = ("red", "green", "blue", "purple", "yellow", "grey")
TYPES = ("ball", "box", "key")
_TEMPLATES = {
    "goto": "go to the {color} {type}",
    "open": "open the {color} door",
    "pickup": "pick up the {color} {type}",
    "unlock": "unlock the {color} door",
}


class Choice(NamedTuple):
    skill: str  # one of SKILLS
    color: str  # one of COLORS
    type: str  # one of TYPES, or "door" for open/unlock

    @property
    def text(self) -> str:
        return _TEMPLATES[self.skill].format(color=self.color, type=self.type)


def _build() -> tuple[Choice, ...]:
    out = []
    for skill in SKILLS:
        types = TYPES if skill in ("goto", "pickup") else ("door",)
        out += [Choice(skill, color, kind) for kind in types for color in COLORS]
    return tuple(out)


CHOICES: tuple[Choice, ...] = _build()
NUM_CHOICES = len(CHOICES)
_INDEX = {c: i for i, c in enumerate(CHOICES)}
_BY_TEXT = {c.text: i for i, c in enumerate(CHOICES)}


def index(skill: str, color: str, kind: str) -> int:
    """Index of a choice; KeyError if it is not one of the 48."""
    return _INDEX[Choice(skill, color, kind)]


def normalise(text: str) -> str:
    """Lower case, punctuation dropped, single spaces: how every goal string is compared."""
    return " ".join(re.findall(r"[a-z]+", text.lower()))


def parse(text: str) -> int | None:
    """Goal text -> choice index, or None if it is not exactly one of the 48 goals."""
    return _BY_TEXT.get(normalise(text))


def skill_choices(skill: str) -> list[int]:
    return [i for i, c in enumerate(CHOICES) if c.skill == skill]
