"""The paper's Figure 4: every method on the three test levels, several seeds, one frame budget.

Methods: flat PPO and flat A2C (train/flat.py, full observation), the pure DQN planner
(train/planner.py --teacher none), the LLM+DQN planner (--teacher llm), and two planners that need
no training and are only evaluated: the pure LLM planner (--planner llm) and the BabyAI bot oracle
(--planner bot). Every method runs on every level through the same command line; nothing is
specific to a level.

Examples:
  python benchmarks/figure4.py                        # the full grid: 6 methods x 3 levels x 3 seeds, 1e6 frames
  python benchmarks/figure4.py --quick                # CI smoke test: 1 seed, 256 frames, tiny networks
  python benchmarks/figure4.py --ray 10.0.0.5:6379    # each (method, level, seed) as a task on a Ray cluster

Evaluation: greedy policies on held-out episode seeds (the planners' eval/* metrics; the flat
runs evaluate with --eval-greedy), every --log-interval frames. The evaluation-only planners are
deterministic given those episodes (the skills' actions are sampled from a fixed key), so they
run once per level, not once per seed. Each run is a folder <run-root>/<level>/<method>-s<seed>;
a finished run is never run again and a killed one resumes, so the command can be repeated.
Writes <run-root>/results.json, <run-root>/<level>.png and <run-root>/figure4.md; the last line
on stdout is one JSON object of all figures.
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
# method -> (script, its flags, trained?)
METHODS = {
    "flat-ppo": ("jaxhrl.programs.flat", ("--algo", "ppo"), True),
    "flat-a2c": ("jaxhrl.programs.flat", ("--algo", "a2c"), True),
    "dqn": ("jaxhrl.programs.planner", ("--teacher", "none"), True),
    "llm-dqn": ("jaxhrl.programs.planner", ("--teacher", "llm"), True),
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


@dataclasses.dataclass(frozen=True)
class Figure4Config:
    levels: tuple[str, ...] = LEVELS
    """Gymnasium ids of the levels."""
    methods: tuple[str, ...] = tuple(METHODS)
    """Methods to run, among flat-ppo, flat-a2c, dqn, llm-dqn, llm, bot."""
    seeds: tuple[int, ...] = (1, 2, 3)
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
    """Further train/planner.py flags for every trained planner run (dqn, llm-dqn), as --flat-args."""
    fixed_planner_args: str = ""
    """Further train/planner.py flags for the fixed planners (llm, bot), e.g. --llm.* flags."""

    def resolved(self) -> Figure4Config:
        """The config with --quick's values applied and run_root filled in."""
        cfg = self
        if cfg.quick:
            cfg = dataclasses.replace(cfg, seeds=cfg.seeds[:1],
                                      frames=min(cfg.frames, 256), log_interval=min(cfg.log_interval, 256),
                                      eval_episodes=min(cfg.eval_episodes, 2), llm_episodes=1,
                                      flat_args=shlex.join(QUICK_FLAT) + " " + cfg.flat_args,
                                      planner_args=shlex.join(QUICK_PLANNER) + " " + cfg.planner_args)
        root = cfg.run_root or pathlib.Path("runs/figure4-quick" if cfg.quick else "runs/figure4")
        return dataclasses.replace(cfg, run_root=root)


def validate(cfg: Figure4Config) -> None:
    for level in cfg.levels:
        try:
            envs.check_env_id(level)
        except ValueError as err:
            raise cli.UsageError(str(err)) from None
    unknown = [m for m in cfg.methods if m not in METHODS]
    if unknown:
        raise cli.UsageError(f"--methods: unknown {' '.join(unknown)} (choose among {' '.join(METHODS)})")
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


def jobs(cfg: Figure4Config) -> list[experiments.Job]:
    """Every (method, level, seed) run, in an order that spreads each level's methods over the pool."""
    out = []
    env = tuple((k, v) for k, v in experiments.SINGLE_THREAD.items()) if cfg.jobs > 1 or cfg.ray else ()
    for seed in cfg.seeds:
        for level in cfg.levels:
            for method in cfg.methods:
                if seed not in run_seeds(cfg, method):
                    continue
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
                out.append(experiments.Job(cfg.run_root / level / f"{method}-s{seed}", script, args,
                                           cfg.frames if trained else None, env))
    return out


def summarise(cfg: Figure4Config) -> dict:
    """{level: {method: figures and curves}} from the run folders."""
    out = {}
    for level in cfg.levels:
        out[level] = {}
        for method in cfg.methods:
            seeds = run_seeds(cfg, method)
            dirs = [cfg.run_root / level / f"{method}-s{s}" for s in seeds]
            if METHODS[method][2]:
                runs = [experiments.metrics(d) for d in dirs]
                final = [r[-1] for r in runs]
                n = min(len(r) for r in runs)
                curves = {"frames": [ln["frames"] for ln in runs[0][:n]],
                          "success_rate": [[ln["eval/success_rate"] for ln in r[:n]] for r in runs],
                          "return_mean": [[ln["eval/return_mean"] for ln in r[:n]] for r in runs]}
                fps = float(np.mean([np.mean([ln["fps"] for ln in r]) for r in runs]))
                frames = final[0]["frames"]
            else:
                final = [json.loads((d / experiments.RESULT).read_text()) for d in dirs]
                final = [{f"eval/{k}": v for k, v in f.items()} for f in final]
                curves, fps, frames = None, None, 0
            success = [f.get("eval/success_rate") for f in final]
            ret = [f.get("eval/return_mean") for f in final]
            (sm, ss), (rm, rs) = experiments.mean_std(success), experiments.mean_std(ret)
            out[level][method] = {
                "seeds": list(seeds), "frames": frames, "trained": METHODS[method][2],
                "episodes": cfg.eval_episodes if method != "llm" else cfg.llm_episodes,
                "success_rate": success, "return_mean": ret, "success_rate_mean": sm, "success_rate_std": ss,
                "return_mean_mean": rm, "return_mean_std": rs, "fps_mean": fps,
                "paper_return": PAPER.get(level, {}).get(method), "curves": curves,
            }
    return out


def plot(level_summary: dict, path: pathlib.Path, level: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for i, (method, s) in enumerate(level_summary.items()):
        colour = f"C{i}"
        for ax, key in zip(axes, ("success_rate", "return_mean")):
            if s["curves"] is None:  # evaluation-only planner: a constant, as in the paper
                ax.axhline(s[f"{key}_mean"], color=colour, linestyle="--", label=f"{method} (no training)")
                continue
            frames = np.array(s["curves"]["frames"])
            curves = np.array(s["curves"][key], float)
            ax.plot(frames, curves.mean(0), color=colour, marker="o", markersize=3,
                    label=f"{method} ({len(s['seeds'])} seed{'s' * (len(s['seeds']) > 1)})")
            ax.fill_between(frames, curves.min(0), curves.max(0), color=colour, alpha=0.2)
    for ax, title in zip(axes, ("held-out success rate (greedy)", "held-out return (greedy)")):
        ax.set_xlabel("frames")
        ax.set_ylim(-0.02, 1.02)  # success rates and BabyAI returns both lie in [0, 1]
        ax.set_title(f"{level}: {title}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _pm(mean, std) -> str:
    return "-" if mean is None else f"{mean:.3f} ± {std:.3f}"


def table(summary: dict) -> str:
    rows = ["| level | method | seeds | frames | episodes | success (mean ± std) | return (mean ± std) | "
            "paper (return) | fps |", "|---|---|---|---|---|---|---|---|---|"]
    for level, methods in summary.items():
        for method, s in methods.items():
            frames = f"{s['frames']:,}" if s["trained"] else "eval only"
            fps = "-" if s["fps_mean"] is None else f"{s['fps_mean']:.0f}"
            rows.append(f"| {level} | {method} | {len(s['seeds'])} | {frames} | {s['episodes']} | "
                        f"{_pm(s['success_rate_mean'], s['success_rate_std'])} | "
                        f"{_pm(s['return_mean_mean'], s['return_mean_std'])} | {s['paper_return'] or '-'} | {fps} |")
    return "\n".join(rows) + "\n"


def main(args=None) -> dict:
    cfg = cli.parse(Figure4Config, args, description=__doc__).resolved()
    try:
        validate(cfg)
    except cli.UsageError as err:
        cli.fail(str(err))
    if cfg.ray:  # before anything is written: a cluster that cannot be used leaves no run root
        try:
            experiments.connect_ray(cfg.ray, cfg.ray_ship_code, cfg.ray_timeout)
        except experiments.ClusterError as err:
            print(f"error: {err}", file=sys.stderr, flush=True)
            # not SystemExit: a ray.init given up on may hold threads that would keep the
            # interpreter from exiting
            os._exit(2)
    try:
        cli.ensure_writable_dir(cfg.run_root)
    except cli.UsageError as err:
        cli.fail(str(err))
    grid = jobs(cfg)
    import tqdm

    todo = sum(not experiments.finished(j) for j in grid)
    bar = tqdm.tqdm(total=todo, desc=f"runs ({len(grid) - todo} of {len(grid)} done before)")
    done = lambda job: bar.update(1)  # noqa: E731
    if cfg.ray:
        experiments.run_ray(grid, cfg.ray, cfg.ray_ship_code, on_done=done)
    else:
        experiments.run_local(grid, cfg.jobs, on_done=done)
    bar.close()
    summary = summarise(cfg)
    for level, methods in summary.items():
        plot(methods, cfg.run_root / f"{level}.png", level)
    (cfg.run_root / "results.json").write_text(json.dumps(summary, indent=1) + "\n")
    (cfg.run_root / "figure4.md").write_text(table(summary))
    print(table(summary))
    figures = {level: {m: {k: v for k, v in s.items() if k != "curves"} for m, s in methods.items()}
               for level, methods in summary.items()}
    print(json.dumps(figures))
    return figures


if __name__ == "__main__":
    main()
