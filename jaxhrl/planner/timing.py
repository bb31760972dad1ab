"""Where a planner run's wall time goes: seconds per part of the host loop, for the logs and the
throughput benchmark (`benchmarks/planner_throughput.py`)."""

from __future__ import annotations

import contextlib
import time

PARTS = ("planner_act", "skill_act", "env_step", "option_ends", "teacher", "replay", "update_wait")
"""planner_act: the Q network at decisions and the epsilon draw; skill_act: the frozen skills'
forward pass and sampling; env_step: stepping (and auto-resetting) the envs; option_ends:
checking subgoals and building transitions; teacher: offers, waits and label lookups; replay:
adding transitions and sampling batches; update_wait: time the loop waits for the gradient steps
of the previous frame, which run in a worker thread beside the envs."""


class Stopwatch:
    def __init__(self):
        self.seconds = dict.fromkeys(PARTS, 0.0)

    @contextlib.contextmanager
    def part(self, name: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] += time.perf_counter() - start

    def pop(self) -> dict[str, float]:
        """``time/<part>_s`` since the last pop, then zeroed."""
        out = {f"time/{name}_s": round(seconds, 3) for name, seconds in self.seconds.items()}
        self.seconds = dict.fromkeys(PARTS, 0.0)
        return out
