"""The paper's Figure 4: every method on the three test levels, several seeds, one frame budget.

Methods: flat PPO and flat A2C (train/flat.py, full observation); the DQN planner (train/planner.py)
taught by nobody (dqn), by the LLM (llm-dqn), by the BabyAI-bot oracle (bot-dqn, --teacher bot)
and by the teacher dial (dial-dqn, --teacher bot --bot-accuracy 0.6: the oracle's label with
probability 0.6, otherwise a random legal choice); and two planners that need no training and are
only evaluated: the pure LLM planner (--planner llm) and the bot oracle (--planner bot). Every
method runs on every level through the same command line; nothing is specific to a level.

Examples:
  python benchmarks/figure4.py                        # the full grid: 8 methods x 3 levels x 3 seeds, 1e6 frames
  python benchmarks/figure4.py --quick                # CI smoke test: 1 seed, 256 frames, tiny networks
  python benchmarks/figure4.py --ray 10.0.0.5:6379    # each (method, level, seed) as a task on a Ray cluster
  python benchmarks/figure4.py --summary-only         # run nothing: summarise what is finished so far

Evaluation: greedy policies on held-out episode seeds (the planners' eval/* metrics; the flat
runs evaluate with --eval-greedy), every --log-interval frames. The evaluation-only planners are
deterministic given those episodes (the skills' actions are sampled from a fixed key), so they
run once per level, not once per seed.

Runs and the archive: each run is a folder <run-root>/<level>/<method>-s<seed>; a finished run is
never run again and a killed one resumes, so the command can be repeated. As each run finishes
its small outputs (metrics.jsonl, config.json, cpu.json with its CPU seconds, provenance.jsonl
with each invocation's commit, XLA flags, library versions and CPU, and an evaluation-only run's
result.json; never checkpoints, replay, tensorboard or label caches) are
copied, file by file through a temporary name, to <archive>/<level>/<method>-s<seed>/:
--archive, default docs/figure4 (none with --quick unless given; --archive "" for none). A run
finished in the archive counts as finished even when its run folder is gone, so the grid can be
spread over days on a machine that does not keep runs/: repeat the command each day and commit
the archive (a run killed with its run folder lost starts again).

Statistics, per level and method: the mean over seeds of the final held-out success rate and
return with a 95% percentile-bootstrap interval of the mean (10,000 resamples from a fixed
generator seed, so the intervals repeat; none with one seed); the same at every curve point (the
plots' bands); the frames at which the seed-mean success curve first reaches 0.5, also per seed
and with a bootstrap interval of the seeds' mean; and the runs' CPU time, in all. A partly done
grid is summarised from what is finished (run folder, else archive); the runs not finished yet
are left out and listed under the table. The summary always covers the whole grid (every
--summary-methods method, by default all, every --summary-levels level, by default the three test
levels, and seeds 1 2 3, plus what --methods, --levels and --seeds add), so a command that runs a
part of it (--methods bot) never writes the record of that part over the record of the rest;
--quick summarises its own grid only.

Denser evaluations of the first frames, where frames to 0.5 success is decided, are a grid of
their own: e.g. --methods bot-dqn dqn --summary-methods bot-dqn dqn --frames 100000
--log-interval 5000 --planner-args="--dqn.eps-fraction 2.5" --run-root runs/figure4-early
--archive docs/figure4-early (epsilon then decays as in the first 100k frames of a 1e6-frame run).

Writes <run-root>/results.json (one row per level and method, curves included),
<run-root>/<level>.png and <run-root>/figure4.md, and copies them to the archive; the last line
on stdout is one JSON object of all figures (no curves).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import shlex
import sys

import numpy as np

from jaxhrl.env import envs
from jaxhrl.runs import cli
from jaxhrl.runs import grid as experiments  # noqa: E402

LEVELS = ("BabyAI-GoToImpUnlock-v0", "BabyAI-UnblockPickup-v0", "BabyAI-GoToObjMazeOpen-v0")
SEEDS = (1, 2, 3)
# method -> (script, its flags, trained?)
METHODS = {
    "flat-ppo": ("jaxhrl.programs.flat", ("--algo", "ppo"), True),
    "flat-a2c": ("jaxhrl.programs.flat", ("--algo", "a2c"), True),
    "dqn": ("jaxhrl.programs.planner", ("--teacher", "none"), True),
    "llm-dqn": ("jaxhrl.programs.planner", ("--teacher", "llm"), True),
    "bot-dqn": ("jaxhrl.programs.planner", ("--teacher", "bot"), True),
    "dial-dqn": ("jaxhrl.programs.planner", ("--teacher", "bot", "--bot-accuracy", "0.6"), True),
    "llm": ("jaxhrl.programs.planner", ("--planner", "llm"), False),
    "bot": ("jaxhrl.programs.planner", ("--planner", "bot"), False),
}
# Returns read by eye from the paper's Fig. 4 (training-time return means, one seed):
# typical value over 0..1e6 frames.
PAPER = {
    "BabyAI-GoToImpUnlock-v0": {"flat-ppo": "~0.06", "flat-a2c": "~0.075", "dqn": "~0.11",
                                "llm-dqn": "~0.13 (last ~0.17)", "llm": "0.133"},
    "BabyAI-UnblockPickup-v0": {"flat-ppo": "~0.08", "flat-a2c": "~0.08", "dqn": "~0.08",
                                "llm-dqn": "~0.15 (last ~0.20)", "llm": "~0.018"},
    "BabyAI-GoToObjMazeOpen-v0": {"flat-ppo": "~0.07", "flat-a2c": "~0.07", "dqn": "~0.15",
                                  "llm-dqn": "~0.20", "llm": "~0.255"},
}
QUICK_FLAT = ("--ppo.num-envs", "4", "--ppo.num-steps", "16", "--ppo.recurrence", "8", "--ppo.minibatches", "2",
              "--ppo.epochs", "1", "--a2c.num-envs", "4", "--a2c.num-steps", "16", "--a2c.recurrence", "8",
              "--net.memory", "16", "--net.conv", "4", "8", "8", "--net.goal", "16")
QUICK_PLANNER = ("--num-envs", "4", "--dqn.warmup", "4", "--dqn.batch-size", "8", "--net.embed", "8",
                 "--net.cell", "8", "--net.hidden", "32", "--net.goal", "16", "--net.word-embed", "8")
DEFAULT_ARCHIVE = "docs/figure4"
SUCCESS_THRESHOLD = 0.5  # the "frames to 0.5 success" figure
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0  # a fixed generator: the same runs give the same intervals on every summary


@dataclasses.dataclass(frozen=True)
class Figure4Config:
    levels: tuple[str, ...] = LEVELS
    """Gymnasium ids of the levels."""
    methods: tuple[str, ...] = tuple(METHODS)
    """Methods to run, among flat-ppo, flat-a2c, dqn, llm-dqn, bot-dqn, dial-dqn, llm, bot."""
    summary_methods: tuple[str, ...] = tuple(METHODS)
    """Methods every summary covers besides --methods (their finished runs, the rest listed as not
    finished yet), so that a command running part of the grid never writes its record over the
    rest's. A grid of some methods only (e.g. denser evaluations of the first frames, in its own
    --run-root and --archive) names just those."""
    summary_levels: tuple[str, ...] = LEVELS
    """Levels every summary covers besides --levels, as --summary-methods does for methods. A grid
    on one level (in its own --run-root and --archive) names just that one."""
    seeds: tuple[int, ...] = SEEDS
    """Seeds of the trained methods."""
    frames: int = 1_000_000
    """Frame budget of every trained run."""
    log_interval: int = 50_000
    """Frames between evaluations (the curves' points)."""
    eval_episodes: int = 32
    """Held-out episodes per evaluation (also the bot planner's episodes)."""
    llm_episodes: int = 16
    """Held-out episodes of the pure LLM planner (slow: seconds per decision with the embedded model)."""
    run_root: pathlib.Path | None = None
    """Where run folders and outputs go; default runs/figure4 (runs/figure4-quick with --quick)."""
    archive: str | None = None
    """Folder that keeps each finished run's small outputs and the summary beyond the run folders
    (commit it); default docs/figure4, none with --quick; "" for none."""
    summary_only: bool = False
    """Run nothing: summarise the runs finished so far (run folders, else the archive)."""
    jobs: int = 2
    """Local runs at once (each then gets one XLA thread); ignored with --ray."""
    ray: str | None = None
    """Address of an existing Ray cluster (e.g. 10.0.0.5:6379, or "auto"): each run is one Ray task."""
    ray_timeout: float = 30.0
    """Seconds to wait for the Ray cluster to accept this driver before giving up."""
    ray_ship_code: bool = True
    """Upload this checkout as the Ray tasks' working_dir (nodes need only the Python environment)."""
    quick: bool = False
    """Smoke test: seeds (1,), 256 frames (one evaluation), 2 eval episodes, 1 LLM episode, tiny
    networks and batches (the flags in QUICK_FLAT / QUICK_PLANNER, before --flat-args/--planner-args)."""
    flat_args: str = ""
    """Further train/flat.py flags for every flat run, one shell-quoted string, e.g.
    --flat-args="--a2c.num-steps 40 --a2c.recurrence 20" (the = keeps a leading -- a value)."""
    planner_args: str = ""
    """Further train/planner.py flags for every trained planner run (dqn, llm-dqn, bot-dqn,
    dial-dqn), as --flat-args."""
    fixed_planner_args: str = ""
    """Further train/planner.py flags for the fixed planners (llm, bot), e.g. --llm.* flags."""

    def resolved(self) -> Figure4Config:
        """The config with --quick's values applied and run_root and archive filled in."""
        cfg = self
        if cfg.quick:
            cfg = dataclasses.replace(cfg, seeds=cfg.seeds[:1],
                                      frames=min(cfg.frames, 256), log_interval=min(cfg.log_interval, 256),
                                      eval_episodes=min(cfg.eval_episodes, 2), llm_episodes=1,
                                      flat_args=shlex.join(QUICK_FLAT) + " " + cfg.flat_args,
                                      planner_args=shlex.join(QUICK_PLANNER) + " " + cfg.planner_args)
        root = cfg.run_root or pathlib.Path("runs/figure4-quick" if cfg.quick else "runs/figure4")
        # A smoke test leaves the repository's archive alone unless asked.
        archive = cfg.archive if cfg.archive is not None else "" if cfg.quick else DEFAULT_ARCHIVE
        return dataclasses.replace(cfg, run_root=root, archive=archive)

    @property
    def archive_root(self) -> pathlib.Path | None:
        return pathlib.Path(self.archive) if self.archive else None


def validate(cfg: Figure4Config) -> None:
    for flag, levels in (("--levels", cfg.levels), ("--summary-levels", cfg.summary_levels)):
        for level in levels:
            try:
                envs.check_env_id(level)
            except ValueError as err:
                raise cli.UsageError(f"{flag}: {err}") from None
    for flag, methods in (("--methods", cfg.methods), ("--summary-methods", cfg.summary_methods)):
        unknown = [m for m in methods if m not in METHODS]
        if unknown:
            raise cli.UsageError(f"{flag}: unknown {' '.join(unknown)} (choose among {' '.join(METHODS)})")
    for name in ("frames", "log_interval", "eval_episodes", "llm_episodes", "jobs"):
        if getattr(cfg, name) <= 0:
            raise cli.UsageError(f"--{name.replace('_', '-')} must be positive, got {getattr(cfg, name)}")
    for name in ("flat_args", "planner_args", "fixed_planner_args"):
        try:
            shlex.split(getattr(cfg, name))
        except ValueError as err:
            raise cli.UsageError(f"--{name.replace('_', '-')}: {err}") from None
    if not cfg.seeds or not cfg.levels or not cfg.methods:
        raise cli.UsageError("--seeds, --levels and --methods must not be empty")


def run_seeds(cfg: Figure4Config, method: str) -> tuple[int, ...]:
    return cfg.seeds if METHODS[method][2] else cfg.seeds[:1]


def job(cfg: Figure4Config, level: str, method: str, seed: int) -> experiments.Job:
    """The run of ``method`` on ``level`` with ``seed``, in <run-root>/<level>/<method>-s<seed>."""
    script, flags, trained = METHODS[method]
    extra = shlex.split(cfg.flat_args if script == "jaxhrl.programs.flat" else
                        cfg.planner_args if trained else cfg.fixed_planner_args)
    if trained:
        args = (*flags, "--env", level, "--seed", str(seed), "--frames", str(cfg.frames),
                "--log-interval", str(cfg.log_interval), "--eval-episodes", str(cfg.eval_episodes),
                "--resume", "--no-progress", *extra)
    else:
        episodes = cfg.llm_episodes if method == "llm" else cfg.eval_episodes
        args = (*flags, "--env", level, "--eval-episodes", str(episodes), *extra)
    env = tuple(experiments.SINGLE_THREAD.items()) if cfg.jobs > 1 or cfg.ray else ()
    return experiments.Job(cfg.run_root / level / f"{method}-s{seed}", script, args,
                           cfg.frames if trained else None, env)


def jobs(cfg: Figure4Config) -> list[experiments.Job]:
    """Every (method, level, seed) run, in an order that spreads each level's methods over the pool."""
    return [job(cfg, level, method, seed) for seed in cfg.seeds for level in cfg.levels
            for method in cfg.methods if seed in run_seeds(cfg, method)]


def archive_dir(cfg: Figure4Config, run: experiments.Job) -> pathlib.Path | None:
    """Where ``run``'s small outputs are archived (None without an archive)."""
    return cfg.archive_root / run.run_dir.relative_to(cfg.run_root) if cfg.archive_root else None


def finished_dir(cfg: Figure4Config, run: experiments.Job) -> pathlib.Path | None:
    """The folder to read ``run``'s finished outputs from: its run folder, else its archive."""
    return experiments.finished_dir(run, archive_dir(cfg, run))


def archive_run(cfg: Figure4Config, run: experiments.Job) -> None:
    if cfg.archive_root:
        experiments.archive(run.run_dir, archive_dir(cfg, run))


def archive_finished(cfg: Figure4Config, grid: list[experiments.Job]) -> None:
    """Archive every run finished in its run folder: runs that ended before the archive existed, or
    while a failure or a kill kept them from being archived as they ended."""
    for run in grid:
        if experiments.finished(run):
            archive_run(cfg, run)


def run_grid(cfg: Figure4Config, grid: list[experiments.Job]) -> None:
    """Run every job finished neither in its run folder nor in the archive, archiving each as it ends."""
    import tqdm

    archive_finished(cfg, grid)
    todo = [run for run in grid if finished_dir(cfg, run) is None]
    bar = tqdm.tqdm(total=len(todo), desc=f"runs ({len(grid) - len(todo)} of {len(grid)} done before)")

    def done(run: experiments.Job) -> None:
        archive_run(cfg, run)  # at once: a kill of the grid later on keeps this run
        bar.update(1)

    try:
        if cfg.ray:
            experiments.run_ray(todo, cfg.ray, cfg.ray_ship_code, on_done=done)
        else:
            experiments.run_local(todo, cfg.jobs, on_done=done)
    finally:
        bar.close()
        # A failed run ends the grid: keep what the others finished by then (the local pool
        # finishes them all before the failure is raised).
        archive_finished(cfg, grid)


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
    cpu = [experiments.cpu_seconds(d) for d in found.values()]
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


def whole_grid(cfg: Figure4Config) -> Figure4Config:
    """``cfg`` widened to the grid a summary covers: every seed of the default grid and every
    --summary-levels level and --summary-methods method besides this command's own (a smoke test,
    --quick: its own only)."""
    if cfg.quick:
        return cfg

    def union(given, default):
        return tuple(dict.fromkeys((*given, *default)))

    # The default seeds first: an evaluation-only planner runs once, under the first seed. The
    # summary's levels and methods first too, so that a summary lists them in one order whatever
    # ran last.
    return dataclasses.replace(cfg, levels=union(cfg.summary_levels, cfg.levels),
                               methods=union(cfg.summary_methods, cfg.methods),
                               seeds=union(SEEDS, cfg.seeds))


def unfinished(cfg: Figure4Config) -> list[str]:
    """<level>/<method>-s<seed> of every run finished neither in its folder nor in the archive."""
    return [run.run_dir.relative_to(cfg.run_root).as_posix() for run in jobs(cfg)
            if finished_dir(cfg, run) is None]


def plot(rows: list[dict], path: pathlib.Path, level: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for row in rows:
        colour = f"C{list(METHODS).index(row['method'])}"  # a method keeps its colour on every level
        for ax, key in zip(axes, ("success", "return")):
            if row["curves"] is None:  # evaluation-only planner: a constant, as in the paper
                ax.axhline(row[key]["mean"], color=colour, linestyle="--",
                           label=f"{row['method']} (no training)")
                continue
            frames, curve = row["curves"]["frames"], row["curves"][key]
            seeds = len(row["seeds"])
            ax.plot(frames, curve["mean"], color=colour, marker="o", markersize=3,
                    label=f"{row['method']} ({seeds} seed{'s' * (seeds > 1)})")
            if curve["ci95"] is not None:
                ax.fill_between(frames, *curve["ci95"], color=colour, alpha=0.2)
    for ax, title in zip(axes, ("held-out success rate (greedy)", "held-out return (greedy)")):
        ax.set_xlabel("frames")
        ax.set_ylim(-0.02, 1.02)  # success rates and BabyAI returns both lie in [0, 1]
        ax.set_title(f"{level}: {title}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.text(0.01, 0.01, "bands: 95% bootstrap interval of the mean over seeds", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _interval(stats: dict) -> str:
    ci = stats["ci95"]
    return f"{stats['mean']:.3f}" + ("" if ci is None else f" [{ci[0]:.3f}, {ci[1]:.3f}]")


def _frames(frames: int | None) -> str:
    return "never" if frames is None else f"{frames:,}"


def _frames_to_half(row: dict) -> str:
    if not row["trained"]:
        return "-"
    per_seed, ci = row["frames_to_0.5_per_seed"], row.get("frames_to_0.5_ci95")
    seeds = f" ({' / '.join(map(_frames, per_seed))})" if len(per_seed) > 1 else ""
    interval = "" if ci is None else f" [{ci[0]:,.0f}, {ci[1]:,.0f}]"
    return _frames(row["frames_to_0.5"]) + seeds + interval


TABLE_HEADER = ("| level | method | seeds | frames | episodes | success: mean [95% CI] "
                "| return: mean [95% CI] | frames to 0.5 success | paper return (read off its plot) | fps |")
TABLE_NOTE = (f"95% CI: percentile bootstrap of the mean over seeds ({BOOTSTRAP_RESAMPLES:,} "
              f"resamples; none with one seed). Frames to {SUCCESS_THRESHOLD} success: the first evaluation "
              "at which the seed-mean success rate reaches it (per seed in parentheses; in brackets the 95% "
              "bootstrap interval of the seeds' mean, when every seed reached it). Paper return: read "
              "by eye from the plot of the paper's Fig. 4 (training-time return, one seed), not a number "
              "the paper states.")


def cpu_note(rows: list[dict]) -> str:
    """The grid's total CPU time so far, as its runs recorded it (user + system, all threads)."""
    runs = sum(len(row["seeds"]) for row in rows)
    unrecorded = sum(row["cpu_unrecorded_runs"] for row in rows)
    hours = sum(row["cpu_hours"] for row in rows)
    note = f"CPU time of the finished runs: {hours:.1f} h over {runs - unrecorded} of them"
    return note + (f" ({unrecorded} finished before runs recorded it)." if unrecorded else ".")


def table(rows: list[dict], missing: list[str] = ()) -> str:
    lines = [TABLE_HEADER, "|---" * (TABLE_HEADER.count("|") - 1) + "|"]
    for row in rows:
        frames = f"{row['frames']:,}" if row["trained"] else "eval only"
        fps = "-" if row["fps_mean"] is None else f"{row['fps_mean']:.0f}"
        episodes = " / ".join(map(str, row["episodes"])) if isinstance(row["episodes"], list) else row["episodes"]
        lines.append(f"| {row['level']} | {row['method']} | {len(row['seeds'])} | {frames} "
                     f"| {episodes} | {_interval(row['success'])} | {_interval(row['return'])} "
                     f"| {_frames_to_half(row)} | {row['paper_return'] or '-'} | {fps} |")
    lines += ["", TABLE_NOTE, "", cpu_note(rows)]
    if missing:
        lines += ["", f"Not finished yet ({len(missing)}): {', '.join(missing)}."]
    return "\n".join(lines) + "\n"


def write_outputs(cfg: Figure4Config, rows: list[dict], missing: list[str]) -> None:
    """results.json, figure4.md and one PNG per level with results, in run_root and the archive."""
    names = ["results.json", "figure4.md"]
    (cfg.run_root / "results.json").write_text(json.dumps(rows, indent=1) + "\n")
    (cfg.run_root / "figure4.md").write_text(table(rows, missing))
    for level in cfg.levels:
        level_rows = [row for row in rows if row["level"] == level]
        if level_rows:
            plot(level_rows, cfg.run_root / f"{level}.png", level)
            names.append(f"{level}.png")
    if cfg.archive_root:
        for name in names:
            experiments.copy_atomic(cfg.run_root / name, cfg.archive_root / name)


def figures(cfg: Figure4Config, rows: list[dict]) -> dict:
    """{level: {method: the row's figures, without curves}}: the last line on stdout."""
    out = {level: {} for level in cfg.levels}
    for row in rows:
        out[row["level"]][row["method"]] = {k: v for k, v in row.items()
                                            if k not in ("level", "method", "curves")}
    return out


def main(args=None) -> dict:
    cfg = cli.parse(Figure4Config, args, description=__doc__).resolved()
    try:
        validate(cfg)
    except cli.UsageError as err:
        cli.fail(str(err))
    if cfg.ray and not cfg.summary_only:  # before anything is written: an unusable cluster leaves no run root
        try:
            experiments.connect_ray(cfg.ray, cfg.ray_ship_code, cfg.ray_timeout)
        except experiments.ClusterError as err:
            print(f"error: {err}", file=sys.stderr, flush=True)
            # not SystemExit: a ray.init given up on may hold threads that would keep the
            # interpreter from exiting
            os._exit(2)
    try:
        for folder in filter(None, (cfg.run_root, cfg.archive_root)):
            cli.ensure_writable_dir(folder)
    except cli.UsageError as err:
        cli.fail(str(err))
    if not cfg.summary_only:
        run_grid(cfg, jobs(cfg))
    whole = whole_grid(cfg)
    archive_finished(whole, jobs(whole))  # so that the archived summary rests on archived runs
    rows, missing = summarise(whole), unfinished(whole)
    write_outputs(whole, rows, missing)
    print(table(rows, missing))
    out = figures(whole, rows)
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
