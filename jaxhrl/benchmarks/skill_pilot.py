"""Skill network pilot: candidates trained with equal compute on one skill's level, then compared.

Example: python benchmarks/skill_pilot.py --cpu-seconds 480 --run-root runs/pilot
Every candidate (a network or observation option of the skill trainer) imitates the BabyAI bot
on --env: half the episodes driven by the bot, half by the learner with the bot labelling every
state (behaviour cloning mixed with DAgger), one XLA thread per run, all candidates at once. A run
is stopped when its process has used --cpu-seconds of CPU time (equal compute whatever else runs
on the machine). Each is then evaluated on --episodes held-out episodes: success rate, and the
fraction of steps where its action equals the bot's on the states it meets (bot agreement: a
network that cannot imitate the bot will not be fixed by more frames). Curves (held-out success
and training-batch bot accuracy against frames) go to <run-root>/pilot.png. A finished candidate
(its cpu.json written) is not trained again. The last line is one JSON object of all figures.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import subprocess
import sys
import time

from jaxhrl.runs import cli
from jaxhrl.runs import grid as experiments

CANDIDATES = {  # name -> the skill trainer's flags
    "basic": (),
    "film": ("--net.film",),
    "bow_film": ("--net.arch", "bow_film"),
    "mem512": ("--net.memory", "512"),
    "full": ("--obs", "full", "--net.film"),
}


@dataclasses.dataclass(frozen=True)
class PilotConfig:
    skill: str = "pickup"
    """Skill trained by every candidate."""
    env: str = "JaxHRL-Pickup-3x3-N18-L1-Far-T128-v0"
    """Level every candidate trains and is evaluated on."""
    candidates: tuple[str, ...] = tuple(CANDIDATES)
    """Candidates, among basic, film, bow_film, mem512, full."""
    cpu_seconds: int = 480
    """CPU time of each candidate's training process."""
    episodes: int = 200
    """Held-out evaluation episodes per candidate."""
    log_interval: int = 51_200
    """Frames between the runs' log lines (each with a 64-episode evaluation)."""
    run_root: pathlib.Path = pathlib.Path("runs/pilot")


def train_command(cfg: PilotConfig, name: str) -> list[str]:
    return [sys.executable, "-m", "jaxhrl.programs.skills", "--recipe", "ppo-curriculum", "--skill", cfg.skill,
            "--env", cfg.env,
            "--frames", "50000000", "--imitation.frames", "50000000", "--imitation.expert-start", "0.5",
            "--imitation.expert-end", "0.5", "--log-interval", str(cfg.log_interval), "--eval-episodes", "64",
            "--no-progress", "--run-dir", str(cfg.run_root / name), *CANDIDATES[name]]


def cpu_seconds(pid: int) -> float:
    fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def train(cfg: PilotConfig) -> None:
    """Run the unfinished candidates at once, each stopped at its CPU budget (resumed if killed)."""
    env = {**os.environ, **experiments.SINGLE_THREAD}
    running = {}
    for name in cfg.candidates:
        if (cfg.run_root / name / "cpu.json").exists():
            continue
        resume = ["--resume"] if (cfg.run_root / name / "config.json").exists() else []
        log = open(cfg.run_root / f"{name}.log", "a")
        running[name] = (subprocess.Popen(train_command(cfg, name) + resume, stdout=log, stderr=log, env=env),
                         time.perf_counter(), log)
    while running:
        time.sleep(5)
        for name, (proc, start, log) in list(running.items()):
            used = cpu_seconds(proc.pid) if proc.poll() is None else None
            if used is not None and used < cfg.cpu_seconds:
                continue
            if proc.poll() is None:
                proc.terminate()  # its last log interval's checkpoint is complete: the run scaffold
            proc.wait()
            log.close()
            (cfg.run_root / name / "cpu.json").write_text(json.dumps(
                {"cpu_s": used, "wall_s": time.perf_counter() - start}) + "\n")
            del running[name]


def report(cfg: PilotConfig) -> dict:
    from jaxhrl.runs.metrics import read_lines
    from jaxhrl.skills.evaluation import evaluate
    from jaxhrl.skills.training import load_policy

    out = {}
    for name in cfg.candidates:
        run_dir = cfg.run_root / name
        lines = read_lines(run_dir / "metrics.jsonl") if (run_dir / "metrics.jsonl").exists() else []
        if not lines:
            out[name] = {"frames": 0}
            continue
        train_cfg, _, params, act = cli.load_run(load_policy, run_dir)
        ev = evaluate(act, params, cfg.env, cfg.episodes, train_cfg.net.memory, train_cfg.view,
                      obs=train_cfg.obs, bot_agreement=True)
        spent = json.loads((run_dir / "cpu.json").read_text()) if (run_dir / "cpu.json").exists() else {}
        out[name] = {"frames": lines[-1]["frames"], **spent, "success_rate": ev["success_rate"],
                     "bot_agreement": ev["bot_agreement"], "episodes": cfg.episodes,
                     "curve": [(ln["frames"], ln.get("eval/success_rate"), ln.get("loss/expert_accuracy"))
                               for ln in lines]}
        print(f"{name:10s} frames {out[name]['frames']:>8d}  success {ev['success_rate']:.3f}  "
              f"bot agreement {ev['bot_agreement']:.3f}", flush=True)
    return out


def plot(summary: dict, path: pathlib.Path, env: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for name, fig_ in summary.items():
        curve = fig_.get("curve") or []
        if curve:
            frames = [c[0] for c in curve]
            ax1.plot(frames, [c[1] for c in curve], marker="o", label=name)
            ax2.plot(frames, [c[2] for c in curve], marker="o", label=name)
    ax1.set(xlabel="frames", ylabel="held-out success (64 episodes)", title=env)
    ax2.set(xlabel="frames", ylabel="bot-action accuracy (training batches)", title="imitation")
    ax1.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(args=None) -> dict:
    cfg = cli.parse(PilotConfig, args, description=__doc__)
    unknown = [c for c in cfg.candidates if c not in CANDIDATES]
    if unknown:
        cli.fail(f"--candidates: unknown {' '.join(unknown)} (choose among {' '.join(CANDIDATES)})")
    from jaxhrl.env import envs

    try:
        envs.check_env_id(cfg.env)
    except ValueError as err:
        cli.fail(str(err))
    cfg.run_root.mkdir(parents=True, exist_ok=True)
    train(cfg)
    summary = report(cfg)
    plot(summary, cfg.run_root / "pilot.png", cfg.env)
    result = {"env": cfg.env, "skill": cfg.skill, "cpu_seconds": cfg.cpu_seconds,
              "candidates": {k: {f: v for f, v in d.items() if f != "curve"} for k, d in summary.items()},
              "plot": str(cfg.run_root / "pilot.png")}
    cli.print_line(result)
    return result


if __name__ == "__main__":
    main()
