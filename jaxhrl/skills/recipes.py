"""Named training recipes of `train/skills.py`: the flags that reproduce a shipped skill.

``--recipe NAME`` stands for the recipe's flags for the run's ``--skill``, placed before the
command's own flags (so any flag given on the command line wins). `expand` does the rewriting;
the recipes are plain flag lists so that a run folder's config.json shows exactly what ran.
"""

from __future__ import annotations


def _far_level(skill: str) -> str:
    return f"JaxHRL-{skill.capitalize()}-3x3-N18-L1-Far-T128-v0"


def _grid(skill: str) -> list[str]:
    """Whole-grid skills on the skill's 3x3 far level: behaviour cloning on 200k frames of offline
    demonstrations of the shortest-route expert, 3 epochs, one process generating them (the four
    skills are meant to run at once on the cores). No online phase: DAgger after cloning lowered
    every skill's success (docs/skills.md)."""
    return [
        "--env", _far_level(skill),
        "--obs", "grid", "--view", "22",
        "--net.arch", "grid", "--net.memory", "0", "--net.channels", "16", "--net.conv", "16", "32", "64",
        "--imitation.expert", "route", "--imitation.demo-frames", "200000", "--imitation.demo-epochs", "3",
        "--imitation.demo-workers", "1", "--imitation.frames", "200000", "--frames", "200000",
        "--eval-episodes", "64", "--log-interval", "51200",
    ]


def _grid_mix(skill: str) -> list[str]:
    """The second stage of the whole-grid skills, meant to start from a `grid` run
    (``--warm-start.run``): 600k frames of demonstrations split equally over the far level and the
    skill's midway levels of the three test levels (closed and open doors, goals in other rooms,
    something already carried, other layouts), 2 epochs."""
    from jaxhrl.env import midway

    levels = [_far_level(skill)]
    levels += [midway.env_id(skill, level) for level, (_, _, skills) in midway.TEST_LEVELS.items() if skill in skills]
    return _grid(skill) + [
        "--imitation.demo-envs", *levels, "--imitation.demo-frames", "600000", "--imitation.demo-epochs", "2",
        "--imitation.frames", "600000", "--frames", "600000",
    ]


def _grid_anneal(skill: str) -> list[str]:
    """The third stage, meant to start from a `grid-mix` run: the same demonstrations (same seed,
    so the same set), 3 more epochs with the learning rate annealed to 0 by a cosine."""
    return _grid_mix(skill) + ["--imitation.demo-epochs", "3", "--imitation.demo-lr-decay"]


def _grid_dagger(skill: str) -> list[str]:
    """The DAgger stage, meant to start from a `grid-mix` run: the same demonstrations plus 300k
    frames driven by that run's policy and labelled by the expert, 2 epochs over both with the
    learning rate annealed to 0. Measured on all four skills: no better than its start
    (docs/skills.md), so not what the shipped set ran."""
    return _grid_mix(skill) + [
        "--imitation.dagger-frames", "300000", "--imitation.demo-lr-decay",
        "--imitation.frames", "900000", "--frames", "900000",
    ]


RECIPES = {"grid": _grid, "grid-mix": _grid_mix, "grid-anneal": _grid_anneal, "grid-dagger": _grid_dagger}


class RecipeError(ValueError):
    """An unknown recipe, or --recipe without --skill."""


def expand(argv: list[str]) -> list[str]:
    """``argv`` with ``--recipe NAME`` (or ``--recipe=NAME``) replaced by the recipe's flags."""
    argv = list(argv)
    for i, arg in enumerate(argv):
        if arg == "--recipe" or arg.startswith("--recipe="):
            name = arg.partition("=")[2] if "=" in arg else (argv[i + 1] if i + 1 < len(argv) else "")
            rest = argv[:i] + argv[i + (1 if "=" in arg else 2):]
            break
    else:
        return argv
    if name not in RECIPES:
        raise RecipeError(f"--recipe must be one of {', '.join(RECIPES)}, got {name!r}")
    skill = next((rest[j + 1] for j, a in enumerate(rest[:-1]) if a == "--skill"), None)
    if skill is None:
        raise RecipeError("--recipe needs --skill")
    return RECIPES[name](skill) + rest
