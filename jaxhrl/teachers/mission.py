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
from jaxhrl.teachers.base import lookup_in

MISSION_LABEL_FILE = "mission_labels.sqlite"


def mission_choice(mission: str) -> int | None:
    """The grammar choice a one-part mission names (its article made definite), or None."""
    return grammar.parse(mission.replace(" a ", " the "))


class MissionTeacher:
    """`teachers.base.Teacher` whose label of a state is `mission_choice` of its mission. Labels
    are kept in a label file, as the oracle's are, so a resumed run knows the labels of the states
    in its replay (they are looked up by state key)."""

    name = "mission"

    def __init__(self, label_path: str | None = None):
        self._store = None
        if label_path is not None:
            from jaxhrl.teachers.store import LabelStore

            self._store = LabelStore(label_path, "mission")
        self._labels: dict[int, int] = {} if self._store is None else self._store.load()
        self._counts = {"queries": 0, "hits": 0, "no_answer": 0}

    def observe(self, env, query: bool = True) -> int:
        from jaxhrl.teachers.bot import state_key

        key = state_key(env)
        if key in self._labels:
            self._counts["hits"] += 1
        elif query:
            self._counts["queries"] += 1
            choice = mission_choice(env.unwrapped.mission)
            self._counts["no_answer"] += choice is None
            self._labels[key] = label = -1 if choice is None else choice
            if self._store is not None:
                self._store.put(key, label, "", "", env.unwrapped.mission, 0.0)
        return key

    def lookup(self, keys):
        return lookup_in(self._labels, keys)

    def ask(self, env, timeout: float | None = None) -> int | None:
        return mission_choice(env.unwrapped.mission)

    def stats(self) -> dict[str, float]:
        return {f"teacher/{k}": float(v) for k, v in self._counts.items()} | {
            "teacher/labels": float(len(self._labels))}

    def close(self) -> None:
        if self._store is not None:
            self._store.close()


def make_mission_teacher(run_dir) -> MissionTeacher:
    pathlib.Path(run_dir).mkdir(parents=True, exist_ok=True)
    return MissionTeacher(str(pathlib.Path(run_dir) / MISSION_LABEL_FILE))
