"""The interface every planner teacher implements (LLM, BabyAI-bot oracle, human), used by the
planner's training loop and by the pure "teacher as planner" baselines.

The training loop calls, in the host (main) thread:

* ``key = teacher.observe(env, query)`` when an option starts: the int64 key of what the teacher
  sees of this state (states that look the same to it share one key and one label). With
  ``query`` True and the key not labelled or pending, a label is requested. **Never blocks**: an
  LLM teacher only enqueues work for its background workers.
* ``labels, has = teacher.lookup(keys)`` before each jitted DQN update: choice index per key
  (int32, -1 where none) and a has-label mask. Never blocks.
* ``teacher.ask(env, timeout)``: a blocking label for this state, or None (the pure-teacher
  planner and the human planner use this; training never does).
* ``teacher.stats()``: counters for the logs (floats), ``teacher.close()``.

Two optional extras, which only a teacher with a queue of pending queries (the LLM cache) has, so
the loop looks them up with ``getattr`` and skips them when absent (the bot answers at once):

* ``teacher.wait(key, timeout)``: block until ``key`` is no longer pending (bounded-lag mode).
* ``teacher.cancel_queued()``: drop the queries not yet sent, once labels no longer change the
  updates (the annealed bonus and margin have reached 0); returns how many.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Teacher(Protocol):
    name: str

    def observe(self, env, query: bool = True) -> int: ...

    def lookup(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def ask(self, env, timeout: float | None = None) -> int | None: ...

    def stats(self) -> dict[str, float]: ...

    def close(self) -> None: ...


def lookup_in(table: dict[int, int], keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`Teacher.lookup` over a plain ``key -> choice`` dict (choice -1 or missing: no label)."""
    labels = np.array([table.get(int(k), -1) for k in keys], np.int32)
    return labels, labels >= 0


BOT_LABEL_FILE = "bot_labels.sqlite"  # the bot oracle's labels in the run folder


def stats_of(teacher) -> dict[str, float]:
    """``teacher.stats()`` without the ``teacher/`` log prefix (tests, benchmarks)."""
    return {k.removeprefix("teacher/"): v for k, v in teacher.stats().items()}
