"""Train a skill policy: by default the shipped whole-grid skill (skills/grid/), cloned from
offline demonstrations of the shortest-route expert; ``--recipe ppo-curriculum`` trains the
paper's recurrent PPO over the skill's curriculum on the egocentric view (the defaults listed
below, which the default recipe overrides).

Examples:
  jaxhrl-skills --skill pickup --run-dir runs/pickup            # the shipped recipe (jaxhrl/skills/recipes.py)
  jaxhrl-skills --recipe ppo-curriculum --skill goto --run-dir runs/goto-ppo
  jaxhrl-skills --recipe ppo-curriculum --skill goto --env BabyAI-GoToObj-v0 --frames 300000 --run-dir runs/x
A recipe's flags come first, so flags given with it win; --resume applies no recipe unless one
is named (the run's saved configuration wins). Writes <run-dir>/metrics.jsonl,
<run-dir>/tensorboard/ and orbax checkpoints in <run-dir>/checkpoints/."""

from __future__ import annotations

import dataclasses
import pathlib

from jaxhrl.env import envs, levels
from jaxhrl.runs import cli
from jaxhrl.runs import config as run_config
from jaxhrl.skills.config import PolicyTrainConfig, SkillTrainConfig, network_config, read_config


def validate(cfg: PolicyTrainConfig) -> PolicyTrainConfig:
    """Check user input before anything is written; returns the config to run."""
    run_dir = pathlib.Path(cfg.run_dir)
    cfg = cli.resume_or_new(cfg)
    if cfg.env is None and cfg.obs == "full":
        raise cli.UsageError("--obs full needs --env (a curriculum changes the grid size)")
    for env_id in filter(None, [cfg.env, *cfg.imitation.demo_envs]):  # no --env: the curriculum's levels
        try:
            envs.check_env_id(env_id)
        except ValueError as err:
            raise cli.UsageError(str(err)) from None
    cli.check_ranges(cfg)
    if cfg.imitation.frames:
        sequences = cfg.learner.num_envs * cfg.learner.num_steps // cfg.learner.recurrence
        if sequences % cfg.imitation.minibatches:
            raise cli.UsageError(f"--imitation.minibatches {cfg.imitation.minibatches} does not divide the "
                                 f"{sequences} sequences of a rollout")
    if cfg.imitation.demo_frames and (cfg.obs != "grid" or cfg.imitation.expert != "route" or cfg.env is None):
        raise cli.UsageError("--imitation.demo-frames needs --obs grid, --imitation.expert route and --env")
    if cfg.imitation.dagger_frames and not cfg.imitation.demo_frames:
        raise cli.UsageError("--imitation.dagger-frames needs --imitation.demo-frames (they are cloned together)")
    if cfg.imitation.expert == "route" and cfg.obs == "view":
        raise cli.UsageError("--imitation.expert route needs a whole-grid observation (--obs grid or full)")
    if cfg.net.plan_steps and cfg.net.arch != "grid":
        raise cli.UsageError("--net.plan-steps needs --net.arch grid (the planner reads the whole grid)")
    if cfg.obs == "grid":
        if cfg.net.arch != "grid":
            raise cli.UsageError("--obs grid needs --net.arch grid")
        check_canvas(cfg)
    elif cfg.view < 3 or cfg.view % 2 == 0:
        raise cli.UsageError(f"--view must be odd and >= 3, got {cfg.view}")
    if cfg.warm_start.run is not None:
        check_warm_start(cfg)
    cli.ensure_writable_dir(run_dir)
    return cfg


def check_canvas(cfg: PolicyTrainConfig) -> None:
    """With --obs grid, every level the run can meet must fit the --view x --view canvas."""
    ids = [cfg.env] if cfg.env is not None else [s.env_id for scene in levels.SCENES[cfg.skill] for s in scene]
    ids += list(cfg.imitation.demo_envs)
    for env_id in ids:
        env = envs.make_env(env_id)
        if env.width > cfg.view or env.height > cfg.view:
            raise cli.UsageError(f"{env_id}'s {env.width}x{env.height} grid does not fit --view {cfg.view} "
                                 "(the grid canvas with --obs grid)")


PLAN_FIELDS = ("plan_steps", "plan_grad_steps", "plan_channels", "plan_radius")  # the route planner's --net


def check_warm_start(cfg: PolicyTrainConfig) -> None:
    source = pathlib.Path(cfg.warm_start.run)
    if not (source / "config.json").exists() or not (source / "checkpoints").is_dir():
        raise cli.UsageError(f"--warm-start.run {str(source)!r} is no run folder (config.json, checkpoints)")
    try:
        source_net = network_config(read_config(source))
    except run_config.ConfigError as err:
        raise cli.UsageError(str(err)) from None
    target = network_config(cfg)
    if target.plan_steps and not source_net.plan_steps and not target.memory:  # a route planner added
        target = dataclasses.replace(target, **{f: getattr(source_net, f) for f in PLAN_FIELDS})
    if source_net != target:
        raise cli.UsageError(f"--warm-start.run {str(source)!r} has another --net or --obs than this run")


def run(cfg: PolicyTrainConfig) -> dict:
    """Validate (bad input: one line, exit 2), train, print the last metrics line."""
    try:
        cfg = validate(cfg)
    except cli.UsageError as err:
        cli.fail(str(err))
    from jaxhrl.skills.training import train  # imports JAX: after validation, so errors are fast

    last = cli.run_trainer(train, cfg)
    return cli.print_line(last)


def main(args=None) -> dict:
    import sys

    from jaxhrl.skills import recipes

    try:
        args = recipes.expand(sys.argv[1:] if args is None else args)
    except recipes.RecipeError as err:
        cli.fail(str(err))
    return run(cli.parse(SkillTrainConfig, args, description=__doc__))


if __name__ == "__main__":
    main()
