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

import pathlib
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from jaxhrl.teachers.cache import LLMConfig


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


def make_teacher(kind: str, llm: LLMConfig, run_dir: pathlib.Path, bot_accuracy: float = 1.0, seed: int = 0):
    """The teacher ``kind``: None, the mission's own goal (`teachers.mission`), the bot oracle (right with probability ``bot_accuracy``,
    otherwise a random goal seeded by ``seed``), or the LLM (or a human, through the same label
    cache), with its labels kept in ``run_dir``."""
    if kind == "none":
        return None
    if kind == "mission":
        from jaxhrl.teachers.mission import make_mission_teacher

        return make_mission_teacher(run_dir)
    if kind == "bot":
        from jaxhrl.teachers.bot import BotTeacher

        pathlib.Path(run_dir).mkdir(parents=True, exist_ok=True)
        return BotTeacher(accuracy=bot_accuracy, seed=seed, label_path=str(pathlib.Path(run_dir) / BOT_LABEL_FILE))
    from jaxhrl.teachers.cache import make_llm_teacher

    if kind == "human":
        return make_llm_teacher(str(run_dir), "human", llm, render_dir=str(run_dir / "human"))
    if llm.backend == "openai":
        return make_llm_teacher(str(run_dir), "openai", llm, base_url=llm.base_url, model=llm.model,
                                structured=llm.structured, api_key_env=llm.api_key_env)
    return make_llm_teacher(str(run_dir), "embedded", llm, n_threads=llm.threads, model_path=llm.model_path)
