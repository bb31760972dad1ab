"""Train a skill policy with recurrent PPO (or A2C) on one BabyAI level.

Example: python train/skills.py --skill goto --env BabyAI-GoToObj-v0 --frames 300000 --run-dir runs/x
Writes <run-dir>/metrics.jsonl, <run-dir>/tensorboard/ and orbax checkpoints in <run-dir>/checkpoints/.
"""

from __future__ import annotations

import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))  # runnable from a checkout

from jaxhrl import cli, envs  # noqa: E402
from jaxhrl.skill_training import (  # noqa: E402
    SkillTrainConfig,
    config_from_json,
    network_config,
    read_config,
)


def validate(cfg: SkillTrainConfig) -> SkillTrainConfig:
    """Check user input before anything is written; returns the config to run."""
    run_dir = pathlib.Path(cfg.run_dir)
    saved = run_dir / "config.json"
    if cfg.resume and saved.exists():
        old = config_from_json(json.loads(saved.read_text()))
        cfg = type(cfg)(**{**old.__dict__, "run_dir": run_dir, "frames": cfg.frames, "resume": True,
                           "progress": cfg.progress})
    elif not cfg.resume and (saved.exists() or (run_dir / "metrics.jsonl").exists()):
        raise cli.UsageError(f"run dir {str(run_dir)!r} already holds a run: pass --resume or pick another")
    if cfg.env is None and (cfg.skill == "flat" or cfg.obs == "full"):
        raise cli.UsageError("--skill flat and --obs full need --env (a curriculum changes the grid size)")
    if cfg.env is not None:  # without --env the skill's curriculum picks the levels
        try:
            envs.check_env_id(cfg.env)
        except ValueError as err:
            raise cli.UsageError(str(err)) from None
    for name in ("frames", "log_interval", "eval_episodes"):
        if getattr(cfg, name) <= 0:
            raise cli.UsageError(f"--{name.replace('_', '-')} must be positive, got {getattr(cfg, name)}")
    if cfg.view < 3 or cfg.view % 2 == 0:
        raise cli.UsageError(f"--view must be odd and >= 3, got {cfg.view}")
    if cfg.warm_start.run is not None:
        check_warm_start(cfg)
    cli.ensure_writable_dir(run_dir)
    return cfg


def check_warm_start(cfg: SkillTrainConfig) -> None:
    source = pathlib.Path(cfg.warm_start.run)
    if not (source / "config.json").exists() or not (source / "checkpoints").is_dir():
        raise cli.UsageError(f"--warm-start.run {str(source)!r} is no run folder (config.json, checkpoints)")
    if network_config(read_config(source)) != network_config(cfg):
        raise cli.UsageError(f"--warm-start.run {str(source)!r} has another --net or --obs than this run")


def main(args=None) -> dict:
    return run(cli.parse(SkillTrainConfig, args, description=__doc__))


def run(cfg: SkillTrainConfig) -> dict:
    """Validate (bad input: one line, exit 2), train, print the last metrics line (also train/flat.py)."""
    try:
        cfg = validate(cfg)
    except cli.UsageError as err:
        cli.fail(str(err))
    from jaxhrl.skill_training import train  # imports JAX: after validation, so errors are fast

    last = train(cfg)
    print(json.dumps(last))
    return last


if __name__ == "__main__":
    main()
