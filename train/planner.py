"""Train the hierarchical planner (a DQN over the 48 skill/goal choices, taught by an LLM, the
BabyAI bot or nobody), or evaluate a planner that needs no training (bot, LLM, human).

With no flags this is the main job: the LLM-augmented DQN planner on BabyAI-GoToImpUnlock-v0 with
the shipped skills (skills/) and the embedded LLM (llama.cpp, model from PyPI).

Examples:
  python train/planner.py                                   # LLM+DQN, defaults
  python train/planner.py --teacher none --frames 1000000   # pure DQN planner (ablation)
  python train/planner.py --planner bot --eval-episodes 200 # bot-oracle planner, prints JSON
Writes <run-dir>/metrics.jsonl, <run-dir>/tensorboard/, orbax checkpoints in <run-dir>/checkpoints/,
<run-dir>/replay.npz and (teacher llm) the label cache <run-dir>/labels.sqlite.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))  # runnable from a checkout

from jaxhrl import cli, envs  # noqa: E402
from jaxhrl.planner_training import PlannerTrainConfig, config_from_json  # noqa: E402


def validate(cfg: PlannerTrainConfig) -> PlannerTrainConfig:
    """Check user input before anything is written; returns the config to run."""
    try:
        envs.check_env_id(cfg.env)
    except ValueError as err:
        raise cli.UsageError(str(err)) from None
    for name in ("frames", "log_interval", "eval_episodes", "num_envs", "max_option_frames", "query_interval"):
        if getattr(cfg, name) <= 0:
            raise cli.UsageError(f"--{name.replace('_', '-')} must be positive, got {getattr(cfg, name)}")
    if not all((cfg.skills_dir / s / "config.json").exists() for s in ("goto", "open", "pickup", "unlock")):
        raise cli.UsageError(f"--skills-dir {str(cfg.skills_dir)!r} lacks one of goto/open/pickup/unlock")
    if cfg.teacher == "llm" and cfg.llm.backend == "openai" and not (cfg.llm.base_url and cfg.llm.model):
        raise cli.UsageError("--llm.backend openai needs --llm.base-url and --llm.model")
    if cfg.planner != "dqn":
        return cfg
    run_dir = pathlib.Path(cfg.run_dir)
    saved = run_dir / "config.json"
    if cfg.resume and saved.exists():
        old = config_from_json(json.loads(saved.read_text()))
        cfg = dataclasses.replace(old, run_dir=run_dir, frames=cfg.frames, resume=True, progress=cfg.progress)
    elif not cfg.resume and (saved.exists() or (run_dir / "metrics.jsonl").exists()):
        raise cli.UsageError(f"run dir {str(run_dir)!r} already holds a run: pass --resume or pick another")
    cli.ensure_writable_dir(run_dir)
    return cfg


def evaluate_fixed_planner(cfg: PlannerTrainConfig) -> dict:
    from jaxhrl import planner_eval
    from jaxhrl.planner_training import make_teacher
    from jaxhrl.skill_set import load_skills

    skills = load_skills(cfg.skills_dir)
    max_option_frames = cfg.max_option_frames
    teacher = None
    if cfg.planner == "bot":
        choose = planner_eval.bot_planner()
    else:  # llm or human: asked at every decision, through the label cache in the run dir
        cli.ensure_writable_dir(cfg.run_dir)
        teacher = make_teacher(cfg, kind=cfg.planner)
        choose = planner_eval.teacher_planner(teacher)
        if cfg.planner == "llm":
            max_option_frames = cfg.query_interval
    try:
        result = planner_eval.evaluate_planner(choose, cfg.env, cfg.eval_episodes, skills, max_option_frames,
                                               cfg.gamma, max_parallel=1 if cfg.planner == "human" else 16)
    finally:
        if teacher is not None:
            teacher.close()
    line = {"env": cfg.env, "episodes": cfg.eval_episodes, "planner": cfg.planner, **result}
    if teacher is not None:
        line.update({k: v for k, v in teacher.stats().items() if k in TEACHER_FIGURES})
    return line


TEACHER_FIGURES = ("teacher/labels", "teacher/invalid", "teacher/errors", "teacher/hit_rate",
                   "teacher/latency_p50", "teacher/latency_p95", "teacher/prompt_tokens")


def main(args=None) -> dict:
    cfg = cli.parse(PlannerTrainConfig, args, description=__doc__)
    try:
        cfg = validate(cfg)
    except cli.UsageError as err:
        cli.fail(str(err))
    if cfg.planner != "dqn":
        line = evaluate_fixed_planner(cfg)
    else:
        from jaxhrl.planner_training import train  # imports JAX: after validation, so errors are fast

        line = train(cfg)
    print(json.dumps(line))
    return line


if __name__ == "__main__":
    main()
