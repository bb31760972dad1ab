"""The Figure 4 grid: its levels, seeds and methods (each method one command line of a program),
the benchmark's options, and the run of each (method, level, seed)."""

from __future__ import annotations

import dataclasses
import pathlib
import shlex

from jaxhrl.env import envs
from jaxhrl.runs import cli
from jaxhrl.runs import grid as experiments

LEVELS = ("BabyAI-GoToImpUnlock-v0", "BabyAI-UnblockPickup-v0", "BabyAI-GoToObjMazeOpen-v0")
SEEDS = (1, 2, 3)
# method -> (script, its flags, trained?)
METHODS = {
    "flat-ppo": ("jaxhrl.programs.flat", ("--algo", "ppo"), True),
    "flat-a2c": ("jaxhrl.programs.flat", ("--algo", "a2c"), True),
    "dqn": ("jaxhrl.programs.planner", ("--teacher", "none"), True),
    "llm-dqn": ("jaxhrl.programs.planner", ("--teacher", "llm"), True),
    "mission-dqn": ("jaxhrl.programs.planner", ("--teacher", "mission"), True),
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


@dataclasses.dataclass(frozen=True)
class Figure4Config:
    levels: tuple[str, ...] = LEVELS
    """Gymnasium ids of the levels."""
    methods: tuple[str, ...] = tuple(METHODS)
    """Methods to run, among flat-ppo, flat-a2c, dqn, llm-dqn, mission-dqn, bot-dqn, dial-dqn, llm, bot."""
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
    """Further train/planner.py flags for every trained planner run (dqn, llm-dqn, mission-dqn,
    bot-dqn, dial-dqn), as --flat-args; the paper's way of teaching is --planner-args="--advice direct"."""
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
