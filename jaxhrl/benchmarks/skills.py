"""Skill benchmark: success on each skill's hardest curriculum level and on commanded goals.

Example: python benchmarks/skills.py --skills-dir skills/grid --episodes 200
For each skill run folder <skills-dir>/<skill> prints success over held-out episodes (a) on the
skill's hardest curriculum level, (b) on that level's small-room twin (`levels.SMALL_ROOMS`: 3x3
rooms of side 4) and (c) commanded inside each test level that can need the skill:
random achievable goals from states the BabyAI bot reached playing the level's own mission (the
`jaxhrl.env.midway` levels, on held-out seeds). UnblockPickup never needs unlock (no locked door);
GoToObjMazeOpen needs only goto and pickup (every door is open). The last line is one JSON object
{skill: {"level": x, "small_rooms": s, "commanded": {test level: y, ...}}}.
"""

from __future__ import annotations

import dataclasses
import pathlib

from jaxhrl.env import grammar
from jaxhrl.runs import cli


@dataclasses.dataclass(frozen=True)
class Args:
    skills_dir: pathlib.Path = pathlib.Path("skills/grid")
    """Folder holding one train/skills.py run folder per skill (goto, open, pickup, unlock)."""
    episodes: int = 200
    """Held-out episodes per measurement."""
    greedy: bool = False
    """Argmax actions instead of sampling them (the planner samples skill actions)."""
    temperature: float | None = None
    """Temperature of the sampled actions; default: the skill set's own, as the planner uses it
    (its skills.json, else 1)."""


def main(argv=None) -> dict:
    args = cli.parse(Args, argv, description=__doc__)
    runs = {s: args.skills_dir / s for s in grammar.SKILLS if (args.skills_dir / s / "config.json").exists()}
    if not runs:
        cli.fail(f"no skill run folders under {str(args.skills_dir)!r}")
    if args.episodes <= 0:
        cli.fail("--episodes must be positive")
    from jaxhrl.env import levels, midway
    from jaxhrl.skills.evaluation import evaluate
    from jaxhrl.skills.frozen import set_temperature, with_temperature
    from jaxhrl.skills.training import load_policy

    temperature = set_temperature(args.skills_dir) if args.temperature is None else args.temperature
    if temperature <= 0:
        cli.fail(f"--temperature must be positive, got {temperature}")

    result = {}
    names = list(midway.TEST_LEVELS)
    print(f"actions sampled at temperature {temperature:g}" if not args.greedy else "greedy actions")
    print(f"{'skill':8s} {'hardest level':38s} {'level':>6s} {'small':>6s} " + " ".join(f"{n[:15]:>15s}" for n in names))
    for skill, run_dir in runs.items():
        cfg, _, params, act = cli.load_run(load_policy, run_dir)
        params = with_temperature(params, temperature)

        def success(env_id):
            return evaluate(act, params, env_id, args.episodes, cfg.net.memory, cfg.view, args.greedy,
                            obs=cfg.obs)["success_rate"]

        hardest = levels.SCENES[skill][-1][-1].env_id
        commanded = {f"BabyAI-{name}-v0": success(midway.env_id(skill, name))
                     for name, (_, _, skills) in midway.TEST_LEVELS.items() if skill in skills}
        result[skill] = {"level": success(hardest), "small_rooms": success(levels.SMALL_ROOMS[skill].env_id),
                         "commanded": commanded}
        cells = [f"{commanded[f'BabyAI-{n}-v0']:15.3f}" if f"BabyAI-{n}-v0" in commanded else f"{'-':>15s}"
                 for n in names]
        print(f"{skill:8s} {hardest:38s} {result[skill]['level']:6.3f} {result[skill]['small_rooms']:6.3f} "
              + " ".join(cells), flush=True)
    cli.print_line(result)
    return result


if __name__ == "__main__":
    main()
