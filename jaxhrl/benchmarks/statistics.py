"""Statistics over seeds, shared by the benchmarks that run several seeds of one configuration
(`figure4`, `ablation`): the mean with a 95 % percentile-bootstrap interval, and the frames at
which a curve first reaches a threshold.

The bootstrap draws from a fixed generator seed, so the same runs give the same intervals on
every summary.
"""

from __future__ import annotations

import numpy as np

BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0
SUCCESS_THRESHOLD = 0.5  # the "frames to 0.5 success" figure


def bootstrap_ci95(values, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED):
    """The 95% percentile-bootstrap interval of the mean over axis 0 (the seeds), as (lo, hi) of
    the shape that is left (a curve's points, or scalars); None with one seed, whose spread is
    unknown. Every point of a curve is resampled with the same seeds, as whole runs are."""
    values = np.asarray(values, float)
    if len(values) < 2:
        return None
    picks = np.random.default_rng(seed).integers(0, len(values), (resamples, len(values)))
    lo, hi = np.percentile(values[picks].mean(axis=1), [2.5, 97.5], axis=0)
    return lo, hi


def seed_statistics(values) -> dict:
    """{"mean", "ci95": [lo, hi] or None, "per_seed"} of per-seed figures (axis 0: the seeds; a
    second axis, if any: a curve's points)."""
    values = np.asarray(values, float)
    ci = bootstrap_ci95(values)
    return {"mean": values.mean(axis=0).tolist(),
            "ci95": None if ci is None else [ci[0].tolist(), ci[1].tolist()], "per_seed": values.tolist()}


def frames_to_reach(frames, curve, threshold: float = SUCCESS_THRESHOLD) -> int | None:
    """The first logged frames at which ``curve`` is at least ``threshold`` (None if never)."""
    return next((int(f) for f, v in zip(frames, curve) if v >= threshold), None)


def frames_to_reach_ci95(per_seed: list[int | None]) -> list[float] | None:
    """The 95% bootstrap interval of the mean over seeds of their frames to the threshold; None
    with one seed or when a seed never reached it (its frames are unknown, not the budget)."""
    if None in per_seed:
        return None
    ci = bootstrap_ci95(per_seed)
    return None if ci is None else [float(ci[0]), float(ci[1])]
