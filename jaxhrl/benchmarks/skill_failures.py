"""Where a goto, pickup or unlock skill fails: does it reach its goal, does it pick up the wrong thing?

Example: python benchmarks/skill_failures.py --run-dir skills/pickup --env JaxHRL-Pickup-2x2-N5-Far-T128-v0
Over held-out episodes (those of train/eval_skill.py) it counts the episodes in which the policy at
some step faced its goal object (goto's verifier) and those in which it picked up an object that is
not the one it needs (the goal, or for unlock the door's key). A pickup policy that faces its goal
in nearly every failed episode lacks the pickup action; one that carries wrong objects lacks
grounding. For unlock, the first stage of its task: it held the door's key at some step (every
success does, so held minus success is the episodes that had the key and did not open the door
in time). The last line is one JSON object.
"""

from __future__ import annotations

import dataclasses
import pathlib

from jaxhrl.env import (
    grammar,
    verifiers,  # noqa: E402
)
from jaxhrl.runs import cli


@dataclasses.dataclass(frozen=True)
class Args:
    run_dir: pathlib.Path
    """A train/skills.py run folder of a goto, pickup or unlock skill."""
    env: str | None = None
    """Level to play; default: the level the run trained on."""
    episodes: int = 200
    """Held-out episodes."""


def goal(env) -> grammar.Choice:
    return grammar.CHOICES[grammar.parse(env.unwrapped.mission)]


def faced_goal(env, action: int) -> bool:
    g = goal(env)
    return verifiers.achieved(env, grammar.index("goto", g.color, g.type))


def _needed(env) -> tuple[str, str]:
    """(type, color) of the object the skill has to carry or reach: unlock needs its door's key."""
    g = goal(env)
    return ("key", g.color) if g.skill == "unlock" else (g.type, g.color)


def picked_up_another(env, action: int) -> bool:
    u = env.unwrapped
    front = verifiers.front_cell(u)
    return (action == u.actions.pickup and u.carrying is None and front is not None and front.can_pickup()
            and (front.type, front.color) != _needed(env))


def held_its_key(env, action: int) -> bool:
    carried = env.unwrapped.carrying
    return carried is not None and (carried.type, carried.color) == _needed(env)


PROBES = {
    "goto": {"faced_goal": faced_goal, "picked_up_another": picked_up_another},
    "pickup": {"faced_goal": faced_goal, "picked_up_another": picked_up_another},
    "unlock": {"held_its_key": held_its_key, "picked_up_another": picked_up_another},
}


def main(argv=None) -> dict:
    args = cli.parse(Args, argv, description=__doc__)
    cli.check_eval_args(args.run_dir, args.episodes, args.env, "skill")
    from jaxhrl.skills.evaluation import evaluate
    from jaxhrl.skills.training import load_policy

    cfg, _, params, act = cli.load_run(load_policy, args.run_dir)
    if cfg.skill not in PROBES:
        cli.fail(f"the run's skill is {cfg.skill!r}: this benchmark reads {', '.join(PROBES)} skills")
    env_id = args.env or cfg.env
    if env_id is None:
        cli.fail("the run trained over its curriculum: pass --env")
    probes = PROBES[cfg.skill]
    result = evaluate(act, params, env_id, args.episodes, cfg.net.memory, cfg.view, obs=cfg.obs, probes=probes)
    out = {"run_dir": str(args.run_dir), "env": env_id, "episodes": args.episodes,
           **{k: result[k] for k in ("success_rate", *probes)}}
    rates = ", ".join(f"{name.replace('_', ' ')} {out[name]:.2f}" for name in probes)
    print(f"{env_id}: success {out['success_rate']:.2f}, {rates} ({args.episodes} episodes)")
    cli.print_line(out)
    return out


if __name__ == "__main__":
    main()
