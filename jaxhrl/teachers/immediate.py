"""Teachers that answer at once, in the caller's thread (the bot oracle, the mission's own goal):
the bookkeeping they share behind the `teachers.base.Teacher` interface.

Every label is kept as it is made, in memory and, with a label file (`store.LabelStore`), on
disk: a resumed run still knows the labels of the states in its replay, which are looked up by
key, and a key cannot be turned back into a state to ask again.
"""

from __future__ import annotations

from jaxhrl.teachers.base import lookup_in


class ImmediateTeacher:
    """Subclasses give ``name``, `state_key` (what the teacher sees of a state) and `choose`
    (the label of a state, or None)."""

    name = ""

    def __init__(self, identity: str, label_path: str | None = None, counters: tuple[str, ...] = ()):
        self._store = None
        if label_path is not None:
            from jaxhrl.teachers.store import LabelStore

            self._store = LabelStore(label_path, identity)
        self._labels: dict[int, int] = {} if self._store is None else self._store.load()
        self._counts = dict.fromkeys(("queries", "hits", "no_answer", *counters), 0)

    def state_key(self, env) -> int:
        raise NotImplementedError

    def choose(self, env, key: int) -> int | None:
        raise NotImplementedError

    def observe(self, env, query: bool = True) -> int:
        key = self.state_key(env)
        if key in self._labels:
            self._counts["hits"] += 1
        elif query:
            self._counts["queries"] += 1
            choice = self.choose(env, key)
            self._counts["no_answer"] += choice is None
            self._labels[key] = label = -1 if choice is None else choice
            if self._store is not None:
                self._store.put(key, label, "", "", env.unwrapped.mission, 0.0)
        return key

    def lookup(self, keys):
        return lookup_in(self._labels, keys)

    def stats(self) -> dict[str, float]:
        return {f"teacher/{k}": float(v) for k, v in self._counts.items()} | {
            "teacher/labels": float(len(self._labels))}

    def close(self) -> None:
        if self._store is not None:
            self._store.close()
