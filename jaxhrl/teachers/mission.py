"""A teacher that always names the mission's own goal: a systematic error at no LLM cost.

The embedded LLM, asked which of the 48 choices comes next, answers with the mission's own object
in almost every state (its agreement with the oracle equals that of this rule), which is wrong
whenever the way there needs a key, a door or a blocker moved first. This teacher labels every
state with the choice the mission itself parses to ("go to a red ball" -> "go to the red ball"),
so a learner's robustness to a consistently wrong teacher can be studied in seconds instead of
LLM-hours. Missions outside the grammar (several parts, "put next to") get no label.
"""

from __future__ import annotations

import pathlib

from jaxhrl.env import grammar
from jaxhrl.teachers.immediate import ImmediateTeacher

MISSION_LABEL_FILE = "mission_labels.sqlite"


def mission_choice(mission: str) -> int | None:
    """The grammar choice a one-part mission names (its article made definite), or None."""
    return grammar.parse(mission.replace(" a ", " the "))


class MissionTeacher(ImmediateTeacher):
    """`teachers.base.Teacher` whose label of a state is `mission_choice` of its mission, kept in a
    label file as the oracle's are."""

    name = "mission"

    def __init__(self, label_path: str | None = None):
        super().__init__("mission", label_path)

    def state_key(self, env) -> int:
        from jaxhrl.teachers.bot import state_key

        return state_key(env)

    def choose(self, env, key: int) -> int | None:
        return mission_choice(env.unwrapped.mission)

    def ask(self, env, timeout: float | None = None) -> int | None:
        return mission_choice(env.unwrapped.mission)


def make_mission_teacher(run_dir) -> MissionTeacher:
    pathlib.Path(run_dir).mkdir(parents=True, exist_ok=True)
    return MissionTeacher(str(pathlib.Path(run_dir) / MISSION_LABEL_FILE))
