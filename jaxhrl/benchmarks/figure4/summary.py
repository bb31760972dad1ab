"""The Figure 4 summary: one results.json row per (level, method) from its finished runs, with
the statistics over seeds of `jaxhrl.benchmarks.statistics`."""

from __future__ import annotations

import json
import pathlib

import numpy as np

from jaxhrl.benchmarks.figure4.methods import METHODS, PAPER, Figure4Config, job, run_seeds
from jaxhrl.benchmarks.figure4.runs import finished_dir
from jaxhrl.benchmarks.statistics import frames_to_reach, frames_to_reach_ci95, seed_statistics
from jaxhrl.runs import cputime
from jaxhrl.runs import grid as experiments


def trained_figures(run_dirs: list[pathlib.Path]) -> dict:
    """Final figures, curves and speed of finished training runs (one folder per seed)."""
    runs = [experiments.metrics(d) for d in run_dirs]
    n = min(len(r) for r in runs)  # the points every seed has logged
    frames = [ln["frames"] for ln in runs[0][:n]]
    curves = {"frames": frames,
              "success": seed_statistics([[ln["eval/success_rate"] for ln in r[:n]] for r in runs]),
              "return": seed_statistics([[ln["eval/return_mean"] for ln in r[:n]] for r in runs])}
    per_seed = [frames_to_reach(frames, c) for c in curves["success"]["per_seed"]]
    return {"frames": min(r[-1]["frames"] for r in runs), "final": [r[-1] for r in runs], "curves": curves,
            "frames_to_0.5": frames_to_reach(frames, curves["success"]["mean"]),
            "frames_to_0.5_per_seed": per_seed, "frames_to_0.5_ci95": frames_to_reach_ci95(per_seed),
            "fps_mean": float(np.mean([np.mean([ln["fps"] for ln in r]) for r in runs]))}


def evaluation_figures(run_dirs: list[pathlib.Path]) -> dict:
    """The figures of finished evaluation-only runs: no training, so no curves or frames."""
    final = [json.loads((d / experiments.RESULT).read_text()) for d in run_dirs]
    return {"frames": 0, "final": [{f"eval/{k}": v for k, v in f.items()} for f in final], "curves": None,
            "frames_to_0.5": None, "frames_to_0.5_per_seed": [None] * len(final), "frames_to_0.5_ci95": None,
            "fps_mean": None}


def evaluation_episodes(run_dir: pathlib.Path) -> int | None:
    """Held-out episodes behind a finished run's figures, as the run itself recorded them (its
    config.json, or an evaluation-only run's result.json): runs made with other
    --eval-episodes than this summary's are reported with their own."""
    config = run_dir / "config.json"
    if config.exists():
        return json.loads(config.read_text()).get("eval_episodes")
    result = run_dir / experiments.RESULT
    return json.loads(result.read_text()).get("episodes") if result.exists() else None


def method_row(cfg: Figure4Config, level: str, method: str, found: dict[int, pathlib.Path]) -> dict:
    """The results.json row of ``method`` on ``level`` from its finished runs ({seed: folder})."""
    trained = METHODS[method][2]
    figures = (trained_figures if trained else evaluation_figures)(list(found.values()))
    final = figures.pop("final")
    cpu = [cputime.cpu_seconds(d) for d in found.values()]
    return {"level": level, "method": method, "trained": trained,
            "seeds": list(found), "missing_seeds": [s for s in run_seeds(cfg, method) if s not in found],
            "cpu_hours": sum(c for c in cpu if c is not None) / 3600, "cpu_unrecorded_runs": cpu.count(None),
            "episodes": _one_or_all([evaluation_episodes(d) for d in found.values()]),
            "success": seed_statistics([f["eval/success_rate"] for f in final]),
            "return": seed_statistics([f["eval/return_mean"] for f in final]),
            "paper_return": PAPER.get(level, {}).get(method), **figures}


def _one_or_all(values: list):
    """The value all seeds share, else every seed's (in seed order)."""
    return values[0] if len(set(values)) == 1 else values


def summarise(cfg: Figure4Config) -> list[dict]:
    """One row per (level, method) with at least one finished run; unfinished seeds are left out."""
    rows = []
    for level in cfg.levels:
        for method in cfg.methods:
            found = {seed: d for seed in run_seeds(cfg, method)
                     if (d := finished_dir(cfg, job(cfg, level, method, seed))) is not None}
            if found:
                rows.append(method_row(cfg, level, method, found))
    return rows


def figures(cfg: Figure4Config, rows: list[dict]) -> dict:
    """{level: {method: the row's figures, without curves}}: the last line on stdout."""
    out = {level: {} for level in cfg.levels}
    for row in rows:
        out[row["level"]][row["method"]] = {k: v for k, v in row.items()
                                            if k not in ("level", "method", "curves")}
    return out
