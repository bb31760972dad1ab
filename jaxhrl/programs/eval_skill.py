"""Evaluate a trained skill run on held-out episodes; the last line is one JSON object.

Example: python train/eval_skill.py --run-dir runs/x --episodes 200
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

from jaxhrl.runs import cli  # noqa: E402


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    run_dir: pathlib.Path
    """A run folder written by train/skills.py."""
    episodes: int = 200
    """Held-out episodes (seeds never used in training)."""
    env: str | None = None
    """Level to evaluate on; default: the level the run trained on."""
    greedy: bool = False
    """Argmax actions instead of sampling them from the policy."""


def main(args=None) -> dict:
    cfg = cli.parse(EvalConfig, args, description=__doc__)
    cli.check_eval_args(cfg.run_dir, cfg.episodes, cfg.env, "skill")
    from jaxhrl.skills.evaluation import evaluate
    from jaxhrl.skills.training import load_policy

    try:
        train_cfg, _, params, act = load_policy(cfg.run_dir)
    except FileNotFoundError:
        cli.fail(f"{str(cfg.run_dir)!r} has no checkpoint yet")
    env_id = cfg.env or train_cfg.env
    result = evaluate(act, params, env_id, cfg.episodes, train_cfg.net.memory, train_cfg.view, cfg.greedy,
                      obs=train_cfg.obs)
    line = {"env": env_id, "episodes": cfg.episodes, **result}
    print(json.dumps(line))
    return line


if __name__ == "__main__":
    main()
