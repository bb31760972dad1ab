"""Evaluate a trained skill run on held-out episodes; the last line is one JSON object.

Example: python train/eval_skill.py --run-dir runs/x --episodes 200
"""

from __future__ import annotations

import dataclasses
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
    bot_agreement: bool = False
    """Also report how often the policy's action equals the BabyAI bot's on the states it meets."""


def main(args=None) -> dict:
    cfg = cli.parse(EvalConfig, args, description=__doc__)
    cli.check_eval_args(cfg.run_dir, cfg.episodes, cfg.env, "skill")
    from jaxhrl.skills.evaluation import evaluate
    from jaxhrl.skills.training import load_policy

    train_cfg, _, params, act = cli.load_run(load_policy, cfg.run_dir)
    env_id = cfg.env or train_cfg.env
    result = evaluate(act, params, env_id, cfg.episodes, train_cfg.net.memory, train_cfg.view, cfg.greedy,
                      obs=train_cfg.obs, bot_agreement=cfg.bot_agreement)
    line = {"env": env_id, "episodes": cfg.episodes, **result}
    return cli.print_line(line)


if __name__ == "__main__":
    main()
