"""The method's ablation: the DQN planner taught by nobody, the LLM and the BabyAI bot, several
seeds each, the same frame budget; success-rate and return curves (mean and 95% percentile-
bootstrap interval of the mean over seeds, as in benchmarks/figure4.py) in one PNG and a markdown
table.

Example: python benchmarks/ablation.py --frames 1000000 --seeds 1 2 3 --jobs 2
Teacher quality sweep: a teacher ``bot@P`` is the bot oracle right with probability P (otherwise
a random goal naming an object on the grid; train/planner.py --bot-accuracy P):
  python benchmarks/ablation.py --teachers none bot@1.0 bot@0.8 bot@0.6 bot@0.4 --frames 200000
How the labels reach the DQN (train/planner.py --advice, tiebreak when not given): an arm
``TEACHER+ADVICE``, e.g. the paper's bonus and margin loss against the default:
  python benchmarks/ablation.py --teachers none mission+direct mission+prior mission --frames 500000
Each (teacher, seed) is a train/planner.py run folder under --run-root; a finished run is not run
again and a killed one resumes, so the command can simply be repeated. The last line is one JSON
object of all figures.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shlex

import numpy as np
import tqdm

from jaxhrl.benchmarks.statistics import seed_statistics
from jaxhrl.runs import cli
from jaxhrl.runs import grid as experiments

PAPER = {"none": "pure DQN ~0.11", "llm": "LLM+DQN ~0.13-0.17", "bot": "-"}  # return at 1e6 frames


@dataclasses.dataclass(frozen=True)
class AblationConfig:
    env: str = "BabyAI-GoToImpUnlock-v0"
    teachers: tuple[str, ...] = ("none", "llm", "bot")
    """Arms: none, llm, bot, mission, or bot@P (the bot oracle right with probability P in [0, 1]),
    each optionally +ADVICE (direct, q-filter, select, prior, prior-select, tiebreak, tiebreak-select: train/planner.py
    --advice; without it the program's default, tiebreak-select)."""
    seeds: tuple[int, ...] = (1, 2, 3)
    frames: int = 1_000_000
    """Frame budget of every run."""
    log_interval: int = 50_000
    eval_episodes: int = 32
    run_root: pathlib.Path = pathlib.Path("runs/ablation")
    jobs: int = 2
    """Runs at once (each then gets one XLA thread)."""
    extra: str = ""
    """Further train/planner.py flags for every run, as one string, e.g. --extra="--bonus 0.3"."""


TEACHERS = ("none", "llm", "bot", "mission")
ADVICE = ("direct", "q-filter", "select", "prior", "prior-select", "tiebreak", "tiebreak-select")


def arm_args(arm: str) -> tuple[str, ...]:
    """train/planner.py flags of an arm: ``bot@0.8+q-filter`` -> --teacher bot --bot-accuracy 0.8
    --advice q-filter."""
    arm, _, advice = arm.partition("+")
    teacher, _, accuracy = arm.partition("@")
    return (("--teacher", teacher) + (("--bot-accuracy", accuracy) if accuracy else ())
            + (("--advice", advice) if advice else ()))


def arm_dir(arm: str) -> str:
    return arm.replace("@", "-p").replace("+", "-")


def check_arm(arm: str) -> bool:
    arm, plus, advice = arm.partition("+")
    if plus and (advice not in ADVICE or arm.startswith("none")):
        return False
    teacher, at, accuracy = arm.partition("@")
    if not at:
        return teacher in TEACHERS
    try:
        return teacher == "bot" and 0.0 <= float(accuracy) <= 1.0
    except ValueError:
        return False


def _job(cfg: AblationConfig, teacher: str, seed: int) -> experiments.Job:
    args = (*arm_args(teacher), "--env", cfg.env, "--seed", str(seed), "--frames", str(cfg.frames),
            "--log-interval", str(cfg.log_interval), "--eval-episodes", str(cfg.eval_episodes), "--resume",
            "--no-progress", *shlex.split(cfg.extra))
    env = tuple(experiments.SINGLE_THREAD.items()) if cfg.jobs > 1 else ()
    return experiments.Job(cfg.run_root / f"{arm_dir(teacher)}-s{seed}", "jaxhrl.programs.planner", args, cfg.frames,
                           env)


def summarise(cfg: AblationConfig) -> dict:
    out = {}
    for teacher in cfg.teachers:
        runs = [[json.loads(ln) for ln in
                 (cfg.run_root / f"{arm_dir(teacher)}-s{s}" / "metrics.jsonl").read_text().splitlines()]
                for s in cfg.seeds]
        final = [r[-1] for r in runs]
        figure = lambda key: [f.get(key) for f in final]  # noqa: E731
        out[teacher] = {
            "seeds": list(cfg.seeds), "frames": final[0]["frames"],
            "success_rate": figure("eval/success_rate"), "return_mean": figure("eval/return_mean"),
            "success_rate_mean": float(np.mean(figure("eval/success_rate"))),
            "success_rate_std": float(np.std(figure("eval/success_rate"))),
            "return_mean_mean": float(np.mean(figure("eval/return_mean"))),
            "return_mean_std": float(np.std(figure("eval/return_mean"))),
            "success_rate_ci95": seed_statistics(figure("eval/success_rate"))["ci95"],
            "return_mean_ci95": seed_statistics(figure("eval/return_mean"))["ci95"],
            "fps_mean": float(np.mean([np.mean([ln["fps"] for ln in r]) for r in runs])),
            "label_fraction": [f.get("teacher/label_fraction") for f in final],
            "labels": [f.get("teacher/labels") for f in final],
            "curves": {"frames": [ln["frames"] for ln in runs[0]],
                       "success_rate": [[ln["eval/success_rate"] for ln in r] for r in runs],
                       "return_mean": [[ln["eval/return_mean"] for ln in r] for r in runs]},
        }
    return out


def plot(summary: dict, path: pathlib.Path, env: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for teacher, s in summary.items():
        frames = np.array(s["curves"]["frames"])
        for ax, key in zip(axes, ("success_rate", "return_mean")):
            n = min(len(frames), *(len(c) for c in s["curves"][key]))
            stats = seed_statistics([c[:n] for c in s["curves"][key]])
            ax.plot(frames[:n], stats["mean"], label=f"teacher {teacher}")
            if stats["ci95"] is not None:  # 95% bootstrap interval of the mean over seeds
                ax.fill_between(frames[:n], *stats["ci95"], alpha=0.2)
    for ax, title in zip(axes, ("held-out success rate", "held-out return")):
        ax.set_xlabel("frames")
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        ax.set_title(f"{env}: {title}")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def table(summary: dict) -> str:
    rows = ["| teacher | seeds | frames | success: mean [95% CI] | return: mean [95% CI] | paper (return) | fps | labels |",
            "|---|---|---|---|---|---|---|---|"]
    for teacher, s in summary.items():
        labels = "-" if s["labels"][0] is None else "/".join(str(int(x)) for x in s["labels"])
        ci = lambda v: "" if v is None else f" [{v[0]:.3f}, {v[1]:.3f}]"  # noqa: E731
        rows.append(f"| {teacher} | {len(s['seeds'])} | {s['frames']:,} | {s['success_rate_mean']:.3f}"
                    f"{ci(s['success_rate_ci95'])} | {s['return_mean_mean']:.3f}{ci(s['return_mean_ci95'])} | "
                    f"{PAPER.get(teacher.partition('@')[0], '-')} | {s['fps_mean']:.0f} | {labels} |")
    return "\n".join(rows) + "\n"


def main(args=None) -> dict:
    cfg = cli.parse(AblationConfig, args, description=__doc__)
    if cfg.frames <= 0 or cfg.jobs <= 0 or not cfg.seeds:
        cli.fail("--frames and --jobs must be positive and --seeds non-empty")
    if not cfg.teachers or not all(check_arm(t) for t in cfg.teachers):
        cli.fail("--teachers must be among none, llm, bot, mission, bot@P (P in [0, 1]), each but none optionally "
                 f"+{', +'.join(ADVICE)}; got {' '.join(cfg.teachers)}")
    cfg.run_root.mkdir(parents=True, exist_ok=True)
    jobs = [_job(cfg, t, s) for s in cfg.seeds for t in cfg.teachers]
    with tqdm.tqdm(total=len(jobs), desc="runs") as bar:
        bar.update(sum(experiments.finished(j) for j in jobs))
        experiments.run_local(jobs, cfg.jobs, on_done=lambda job: bar.update(1))
    summary = summarise(cfg)
    plot(summary, cfg.run_root / "ablation.png", cfg.env)
    (cfg.run_root / "ablation.md").write_text(table(summary))
    print(table(summary))
    figures = {t: {k: v for k, v in s.items() if k != "curves"} for t, s in summary.items()}
    (cfg.run_root / "results.json").write_text(json.dumps(summary, indent=1))
    cli.print_line({"env": cfg.env, **figures})
    return figures


if __name__ == "__main__":
    main()
