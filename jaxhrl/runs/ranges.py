"""The range of every number of a run config, and the check that holds it.

`check_ranges` checks every number of a config (nested configs and tuples included) against
its range before a program writes anything, and again when a saved config is loaded: a number is
positive unless `RANGES` says otherwise, and never NaN or
infinite. A new numeric option is thus checked from the start; one that may be 0 or negative
needs its entry.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple


class ConfigError(ValueError):
    """config.json does not match the config class (bad JSON, unknown or missing keys, bad types), or a
    number is outside its range."""


class Range(NamedTuple):
    """``low < x`` (``low <= x`` with ``closed_low``) and ``x < high`` (or ``<=``); None: unbounded."""

    low: float | None = 0
    high: float | None = None
    closed_low: bool = False
    closed_high: bool = True

    def __contains__(self, x) -> bool:
        if not math.isfinite(x):
            return False
        if self.low is not None and (x < self.low or (x == self.low and not self.closed_low)):
            return False
        return self.high is None or x < self.high or (x == self.high and self.closed_high)

    def describe(self) -> str:
        if self.high is None:
            if self.low is None:
                return "a finite number"
            if self.low == 0 and not self.closed_low:
                return "positive"
            return f"{'>=' if self.closed_low else '>'} {self.low}"
        lo = "(-inf" if self.low is None else f"{'[' if self.closed_low else '('}{self.low}"
        return f"in {lo}, {self.high}{']' if self.closed_high else ')'}"


POSITIVE = Range()
NON_NEGATIVE = Range(0, None, True)
FRACTION = Range(0, 1, True, True)  # [0, 1]
ANY = Range(None, None)
# Numbers that may be 0, negative or are bounded above, by field name or "Class.field" (the
# class wins); every other number must be positive.
RANGES: dict[str, Range] = {
    "seed": Range(0, 2**31 - 1, True),
    "seeds": Range(0, 2**31 - 1, True),
    "gamma": Range(0, 1),  # (0, 1]
    "gae_lambda": FRACTION,
    "entropy_coef": NON_NEGATIVE,
    "value_coef": NON_NEGATIVE,
    "pickup_bias": ANY,
    "id_embed": NON_NEGATIVE,  # 0: one-hot ids
    "memory": NON_NEGATIVE,  # 0: no LSTM (a policy that sees the whole grid)
    "plan_steps": NON_NEGATIVE,  # 0: no route planner
    "ImitationConfig.frames": NON_NEGATIVE,  # 0: no imitation
    "demo_frames": NON_NEGATIVE,  # 0: no offline demonstrations
    "dagger_frames": NON_NEGATIVE,  # 0: cloning on the expert's demonstrations only
    "critic_warmup": NON_NEGATIVE,  # 0: PPO trains actor and critic from its first update
    "demo_noise": FRACTION,
    "demo_noise_actions": Range(1, 6, True, True),  # left, right, forward, pickup, drop, toggle
    "expert_start": FRACTION,
    "expert_end": FRACTION,
    "rmsprop_decay": Range(0, 1, True, False),
    "t_up": FRACTION,
    "t_down": FRACTION,
    "bonus": NON_NEGATIVE,
    "margin_weight": NON_NEGATIVE,  # 0: the teacher acts through the bonus only (the paper)
    "bonus_anneal_frames": NON_NEGATIVE,  # 0: no annealing
    "target_tau": Range(0, 1),
    "eps_start": FRACTION,
    "eps_end": FRACTION,
    "eps_fraction": NON_NEGATIVE,  # above 1: still decaying at the end (a longer run's first frames)
    "retries": NON_NEGATIVE,
    "backoff": NON_NEGATIVE,
    "max_delay": NON_NEGATIVE,
    "breaker_cooldown": NON_NEGATIVE,
    "label_lag_frames": Range(-1, None, True),  # -1: never wait for a label
    "bot_accuracy": FRACTION,
    "explore_advice": FRACTION,
    "filter_delta": FRACTION,
    "tiebreak_budget": NON_NEGATIVE,  # 0: no budget per episode
    "probe_envs": NON_NEGATIVE,  # 0: no probe envs
    "audit_fraction": FRACTION,
    "prior_weight": POSITIVE,
    "PlannerThroughputArgs.frames": Range(32, None, True),  # two frames of its 16 envs
}


def range_of(cls, field: dataclasses.Field) -> Range:
    return RANGES.get(f"{cls.__name__}.{field.name}", RANGES.get(field.name, POSITIVE))


def check_ranges(cfg, prefix: str = "--", sep: str = "-") -> None:
    """Raise ConfigError naming the first number of ``cfg`` outside its range, as an option
    (``--dqn.batch-size must be positive, got 0``); ``prefix="", sep="_"`` names JSON keys."""

    def walk(obj, path):
        for f in dataclasses.fields(obj):
            value, name = getattr(obj, f.name), f"{path}{f.name.replace('_', sep)}"
            if dataclasses.is_dataclass(value):
                walk(value, f"{name}.")
                continue
            values = value if isinstance(value, (tuple, list)) else (value,)
            for v in values:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    continue
                allowed = range_of(type(obj), f)
                if v not in allowed:
                    raise ConfigError(f"{prefix}{name} must be {allowed.describe()}, got {value}")

    walk(cfg, "")
