"""The teacher's side of the planner's training loop: rate-limited offers of option-start states,
the labels merged into replay batches, the bounded-lag waits, the annealing of the teacher's
influence, and its log figures."""

from __future__ import annotations

import time

import numpy as np

from jaxhrl.planner.config import PRIOR_ADVICE, TIEBREAK_ADVICE, PlannerTrainConfig
from jaxhrl.planner.options import OptionRunner
from jaxhrl.teachers.bot import bot_choice

AUDIT_BUCKETS = 1000  # a state is audited when its key falls in the first share of this many buckets


class Teaching:
    """The teacher's side of the loop: rate-limited offers, label merging, the bounded-lag
    waits, its log figures."""

    def __init__(self, teacher, cfg: PlannerTrainConfig):
        self.teacher, self.cfg = teacher, cfg
        self.keys = np.zeros(cfg.num_envs, np.int64)  # teacher key of each env's option start
        self.last_query = np.full(cfg.num_envs, -(10**9), np.int64)  # env frame of its last query
        self.blocked_s = 0.0  # time spent inside non-blocking teacher calls (should stay ~0)
        self.sampled = self.labelled = 0
        self.decisions: list[int] = []  # keys of the option starts since the last log line
        self.bounded = cfg.label_lag_frames >= 0
        self.waiting: dict[int, tuple[int, int]] = {}  # env -> (key, env frame) of its open query
        self.wait_s, self.waits = 0.0, 0
        self.silenced = False  # queries stopped for good (the teacher annealed away)
        # The oracle's choice of an audited share of the queried states (for the logs only).
        self.audit_below = int(cfg.audit_fraction * AUDIT_BUCKETS)
        self.oracle: dict[int, int] = {}

    def offer(self, runner: OptionRunner, idx, env_frames: np.ndarray, querying: bool = True) -> None:
        """``querying`` False: states are still keyed (for the label fraction) but none is sent,
        and the queries still queued are dropped."""
        if self.teacher is None:
            return
        if not querying and not self.silenced:
            self.silenced = True
            cancel = getattr(self.teacher, "cancel_queued", None)  # the bot answers at once: nothing queued
            if cancel is not None:
                cancel()
        t = time.perf_counter()
        for i in idx:
            query = querying and env_frames[i] - self.last_query[i] >= self.cfg.query_interval
            self.keys[i] = key = self.teacher.observe(runner.vec.envs[i], query)
            self.decisions.append(key)
            if query and key % AUDIT_BUCKETS < self.audit_below and key not in self.oracle:
                choice = bot_choice(runner.vec.envs[i])
                self.oracle[key] = -1 if choice is None else choice
            if query:
                self.last_query[i] = env_frames[i]
                if self.bounded:
                    self.waiting[i] = (key, env_frames[i])
        self.blocked_s += time.perf_counter() - t

    def bound_lag(self, env_frames: np.ndarray) -> None:
        """Bounded-lag mode: wait for each queried label that is older than the bound in frames
        of its env. Off by default (the loop never waits)."""
        if not self.waiting:
            return
        wait = getattr(self.teacher, "wait", None)  # teachers that answer at once have nothing to wait for
        cfg = self.cfg
        for i, (key, frame) in list(self.waiting.items()):
            if wait is None or wait(key, 0):
                del self.waiting[i]
            elif env_frames[i] - frame >= cfg.label_lag_frames:
                t = time.perf_counter()
                # A request is bounded by its timeout and retries, so this wait ends.
                wait(key, (cfg.llm.retries + 1) * (cfg.llm.timeout + cfg.llm.max_delay))
                self.wait_s += time.perf_counter() - t
                self.waits += 1
                del self.waiting[i]

    def labels(self, keys: np.ndarray):
        """(label, has label, the oracle's audited choice or -1) per key."""
        oracle = np.array([self.oracle.get(int(k), -1) for k in keys], np.int32) if self.oracle else \
            np.full(len(keys), -1, np.int32)
        if self.teacher is None:
            return np.zeros(len(keys), np.int32), np.zeros(len(keys), bool), oracle
        t = time.perf_counter()
        labels, has = self.teacher.lookup(keys)
        self.blocked_s += time.perf_counter() - t
        self.sampled += len(keys)
        self.labelled += int(has.sum())
        return labels, has, oracle

    def pop_stats(self) -> dict:
        if self.teacher is None:
            return {}
        out = dict(self.teacher.stats())
        out["teacher/label_fraction"] = self.labelled / max(1, self.sampled)
        _, has = self.teacher.lookup(np.array(self.decisions, np.int64))
        out["teacher/decision_label_fraction"] = float(has.mean()) if len(has) else 0.0
        out["teacher/decisions"] = float(len(self.decisions))
        out["teacher/blocked_s"] = self.blocked_s
        out["teacher/wait_s"], out["teacher/waits"] = self.wait_s, float(self.waits)
        self.sampled = self.labelled = 0
        self.decisions = []
        return out


def teacher_scale(cfg: PlannerTrainConfig, frames: int) -> float:
    """The annealed fraction of the teacher's influence: 1, or 1 -> 0 over --bonus-anneal-frames."""
    if cfg.bonus_anneal_frames <= 0:
        return 1.0
    return max(0.0, 1.0 - frames / cfg.bonus_anneal_frames)


def bonus_scale(cfg: PlannerTrainConfig, frames: int) -> float:
    """lambda now (0 with --advice prior: the teacher reaches the DQN only through its prior)."""
    return 0.0 if cfg.advice in PRIOR_ADVICE else cfg.bonus * teacher_scale(cfg, frames)


def margin_scale(cfg: PlannerTrainConfig, frames: int) -> float:
    if cfg.advice in PRIOR_ADVICE:
        return 0.0
    return teacher_scale(cfg, frames) if cfg.anneal_margin else 1.0


def tiebreak_delta(cfg: PlannerTrainConfig, frames: int) -> float:
    """--advice tiebreak: how far below the best Q-value the prior's choice may be and still be
    taken now (--filter-delta, annealed with the bonus)."""
    return cfg.filter_delta * teacher_scale(cfg, frames)


def teacher_heard(cfg: PlannerTrainConfig, frames: int) -> bool:
    """Whether labels still change the updates (or the advisor, which learns them throughout).
    Once the bonus and the margin loss are both annealed to 0 no new query is sent: an embedded
    LLM would otherwise hold a core to the end."""
    if cfg.advice in TIEBREAK_ADVICE:  # the prior decides nothing once delta is 0
        return tiebreak_delta(cfg, frames) > 0 or cfg.explore_advice > 0
    return (bonus_scale(cfg, frames) > 0 or margin_scale(cfg, frames) * cfg.dqn.margin_weight > 0
            or cfg.explore_advice > 0 or cfg.advice in PRIOR_ADVICE)
