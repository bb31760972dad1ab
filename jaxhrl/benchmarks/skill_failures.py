"""Where a goto or pickup skill fails: does it reach its goal, and does it pick up the wrong thing?

Example: python benchmarks/skill_failures.py --run-dir skills/pickup --env JaxHRL-Pickup-2x2-N5-Far-T128-v0
Over held-out episodes (those of train/eval_skill.py) it counts the episodes in which the policy at
some step faced its goal object (goto's verifier) and those in which it picked up an object that is
not its goal. A pickup policy that faces its goal in nearly every failed episode lacks the pickup
action; one that carries wrong objects lacks grounding. The last line is one JSON object.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

from jaxhrl.env import (
    grammar,
    verifiers,  # noqa: E402
)
from jaxhrl.runs import cli


@dataclasses.dataclass(frozen=True)
class Args:
    run_dir: pathlib.Path
    """A train/skills.py run folder of a goto or pickup skill."""
    env: str | None = None
    """Level to play; default: the level the run trained on."""
    episodes: int = 200
    """Held-out episodes."""


def goal(env) -> grammar.Choice:
    return grammar.CHOICES[grammar.parse(env.unwrapped.mission)]


def faced_goal(env, action: int) -> bool:
    g = goal(env)
    return verifiers.achieved(env, grammar.index("goto", g.color, g.type))


def picked_up_another(env, action: int) -> bool:
    u = env.unwrapped
    front, g = verifiers.front_cell(u), goal(env)
    return (action == u.actions.pickup and u.carrying is None and front is not None and front.can_pickup()
            and (front.type, front.color) != (g.type, g.color))


def main(argv=None) -> dict:
    args = cli.parse(Args, argv, description=__doc__)
    cli.check_eval_args(args.run_dir, args.episodes, args.env, "skill")
    from jaxhrl.skills.evaluation import evaluate
    from jaxhrl.skills.training import load_policy

    cfg, _, params, act = cli.load_run(load_policy, args.run_dir)
    if cfg.skill not in ("goto", "pickup"):
        cli.fail(f"the run's skill is {cfg.skill!r}: this benchmark reads goto and pickup skills")
    env_id = args.env or cfg.env
    if env_id is None:
        cli.fail("the run trained over its curriculum: pass --env")
    result = evaluate(act, params, env_id, args.episodes, cfg.net.memory, cfg.view,
                      probes={"faced_goal": faced_goal, "picked_up_another": picked_up_another})
    out = {"run_dir": str(args.run_dir), "env": env_id, "episodes": args.episodes,
           **{k: result[k] for k in ("success_rate", "faced_goal", "picked_up_another")}}
    print(f"{env_id}: success {out['success_rate']:.2f}, faced the goal {out['faced_goal']:.2f}, "
          f"picked up another object {out['picked_up_another']:.2f} ({args.episodes} episodes)")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
