"""Skill benchmark: success on each skill's hardest curriculum level and on commanded goals.

Example: python benchmarks/skills.py --skills-dir skills --episodes 200
For each skill run folder <skills-dir>/<skill> (as written by train/skills.py) prints success over
held-out episodes (a) on the skill's hardest curriculum level and (b) inside GoToImpUnlock when
commanded with random achievable goals from states the BabyAI bot reached (see jaxhrl/skills/commanded.py),
with mean steps to success. The last line is one JSON object.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

from jaxhrl.env import grammar  # noqa: E402
from jaxhrl.runs import cli


@dataclasses.dataclass(frozen=True)
class Args:
    skills_dir: pathlib.Path = pathlib.Path("skills")
    """Folder holding one train/skills.py run folder per skill (goto, open, pickup, unlock)."""
    episodes: int = 200
    """Held-out episodes per measurement."""
    commanded_env: str = "BabyAI-GoToImpUnlock-v0"
    """Level in which skills are commanded."""
    max_option_steps: int = 128
    """Steps a commanded skill gets to reach its goal."""


def main(argv=None) -> dict:
    args = cli.parse(Args, argv, description=__doc__)
    runs = {s: args.skills_dir / s for s in grammar.SKILLS if (args.skills_dir / s / "config.json").exists()}
    if not runs:
        cli.fail(f"no skill run folders under {str(args.skills_dir)!r}")
    if args.episodes <= 0:
        cli.fail("--episodes must be positive")
    from jaxhrl.env import levels
    from jaxhrl.skills.commanded import commanded_success
    from jaxhrl.skills.evaluation import evaluate
    from jaxhrl.skills.training import load_policy

    result = {}
    print(f"{'skill':8s} {'hardest level':30s} {'level':>6s} {'commanded':>10s} {'steps':>6s}")
    for skill, run_dir in runs.items():
        cfg, _, params, act = load_policy(run_dir)
        hardest = levels.SCENES[skill][-1][-1].env_id
        level = evaluate(act, params, hardest, args.episodes, cfg.net.memory, cfg.view)["success_rate"]
        cmd = commanded_success(act, params, skill, args.commanded_env, args.episodes, cfg.net.memory, cfg.view,
                                max_steps=args.max_option_steps)
        result[skill] = {"level": level, "commanded": cmd["success_rate"],
                         "commanded_mean_steps": cmd["mean_steps_to_success"]}
        steps = "-" if cmd["mean_steps_to_success"] is None else f"{cmd['mean_steps_to_success']:.0f}"
        print(f"{skill:8s} {hardest:30s} {level:6.2f} {cmd['success_rate']:10.2f} {steps:>6s}", flush=True)
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
