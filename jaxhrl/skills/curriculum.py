"""The paper's Algorithm 2: walk scenes of levels of rising difficulty by evaluation success.

After each training interval the agent is evaluated on dedicated episodes of its current level,
giving a success rate P. Then:

* P >= t_up: advance a level (past the scene's last level the scene is finished);
* P < t_down and not on the scene's first level: step back a level;
* otherwise the interval was an attempt without progress; after ``max_attempts`` of them the
  agent moves to the next unfinished scene (wrapping around), at its first level.

Attempts are counted per level (any level change resets them), training stops when every scene
is finished (or at the frame budget), and the state is plain JSON so a killed run resumes.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    t_up: float = 0.6
    """Advance a level when the evaluation success rate is at least this."""
    t_down: float = 0.3
    """Step back a level when the evaluation success rate is below this."""
    max_attempts: int = 3
    """Intervals without progress on one level before moving to the next scene (the paper's M)."""
    then_hardest: bool = False
    """Once every scene is finished, go on training on the hardest level (the last scene's last)
    until the frame budget, instead of stopping (Algorithm 2 stops)."""


@dataclasses.dataclass
class Curriculum:
    scenes: list[list[str]]  # env ids, per scene, easiest first
    cfg: CurriculumConfig = CurriculumConfig()
    scene: int = 0
    level: int = 0
    attempts: int = 0
    finished: list[bool] = dataclasses.field(default_factory=list)

    def __post_init__(self):
        if not self.finished:
            self.finished = [False] * len(self.scenes)

    @property
    def done(self) -> bool:
        return all(self.finished)

    @property
    def env_id(self) -> str:
        return self.scenes[self.scene][self.level]

    def update(self, success_rate: float) -> str:
        """Apply one evaluation result; returns what happened (for the logs)."""
        if success_rate >= self.cfg.t_up:
            self.level += 1
            self.attempts = 0
            if self.level < len(self.scenes[self.scene]):
                return "advance"
            self.finished[self.scene] = True
            return "scene finished" if self._next_scene() else "all scenes finished"
        if success_rate < self.cfg.t_down and self.level > 0:
            self.level -= 1
            self.attempts = 0
            return "step back"
        self.attempts += 1
        if self.attempts >= self.cfg.max_attempts:
            self._next_scene()
            return "next scene"
        return "stay"

    def _next_scene(self) -> bool:
        """Move to the first level of the next unfinished scene, wrapping around (the current
        scene comes last, so it restarts only if it is the only one left); False if none is."""
        n = len(self.scenes)
        for candidate in ((self.scene + k) % n for k in range(1, n + 1)):
            if not self.finished[candidate]:
                self.scene, self.level, self.attempts = candidate, 0, 0
                return True
        return False

    def to_json(self) -> dict:
        return {"scene": self.scene, "level": self.level, "attempts": self.attempts, "finished": self.finished}

    def load_json(self, data: dict) -> None:
        self.scene, self.level, self.attempts = data["scene"], data["level"], data["attempts"]
        added = len(self.scenes) - len(data["finished"])  # scenes appended since the run was saved
        self.finished = list(data["finished"]) + [False] * added
        if added and self.level >= len(self.scenes[self.scene]):  # it had finished every old scene
            self._next_scene()
