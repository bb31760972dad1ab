"""Throughput: MiniGrid env-only steps/s vs end-to-end PPO training frames/s, from one run.

Example: python benchmarks/throughput.py --env BabyAI-GoToObj-v0 --view 11
Measures, interleaved and repeated (medians reported): env-only steps/s with minigrid's observation
code and with the fast path (random actions, same view, same number of envs), and end-to-end PPO
training frames/s on minigrid's observations, on the fast path, and on the fast path with the
update overlapped, and the PPO update alone (the learner's bound). The last line is one JSON
object with every figure.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import platform
import statistics
import time

from jaxhrl.env import envs
from jaxhrl.nets.actor_critic import NetworkConfig
from jaxhrl.runs import cli


@dataclasses.dataclass(frozen=True)
class Args:
    env: str = "BabyAI-GoToObj-v0"
    """Gymnasium id to measure."""
    view: int = 11
    """Egocentric view size."""
    num_envs: int = 64
    """Environments in the host loop (the same for both measurements)."""
    env_seconds: float = 8.0
    """Duration of each env-only measurement."""
    train_updates: int = 8
    """PPO updates (of num_envs x 40 frames) per training measurement, after one warm-up update."""
    repeats: int = 3
    """Repeats of each measurement; medians are reported."""
    seed: int = 0
    """Seed of levels, actions and parameters."""
    net: NetworkConfig = NetworkConfig()
    """The skill network measured (bow_film_learner_frames_per_s: the same with --net.arch bow_film;
    grid_learner_frames_per_s: the whole-grid skill network, `GRID_SKILL`, on a 22x22 grid;
    grid_plan_learner_frames_per_s: the same with its route planner, --net.plan-steps 64)."""


def env_only_steps_per_s(args: Args, fast: bool) -> float:
    """Random actions through the VecEnv the learner uses (same view, envs, auto-reset)."""
    import numpy as np

    from jaxhrl.env.vecenv import VecEnv

    vec = VecEnv(args.env, args.num_envs, lambda i, e: envs.train_seed(args.seed, i, e), args.view, fast=fast)
    vec.reset()
    rng = np.random.default_rng(args.seed)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < args.env_seconds:
        vec.step(rng.integers(0, 6, args.num_envs))
        steps += args.num_envs
    return steps / (time.perf_counter() - start)


# The whole-grid skill network as the shipped skills configure it, on a 22x22 level: fields of
# Args (the observation, --obs grid, is not one: the measurements pass it themselves).
GRID_SKILL = {"env": "BabyAI-GoToImpUnlock-v0", "view": 22,
              "net": NetworkConfig(arch="grid", memory=0, channels=16, conv=(16, 32, 64))}


def _ppo(args: Args, fast: bool, obs: str = "view"):
    """A fresh PPO state, its jitted update and a rollout collector, as the training loop builds them."""
    import jax

    from jaxhrl.env.vecenv import VecEnv
    from jaxhrl.rl import learners
    from jaxhrl.rl.rollout import RolloutCollector
    from jaxhrl.skills.config import SkillTrainConfig
    from jaxhrl.skills.training import build

    cfg = SkillTrainConfig(skill="goto", run_dir=pathlib.Path("unused"), env=args.env, view=args.view,
                           seed=args.seed, ppo=learners.PPOConfig(num_envs=args.num_envs), net=args.net, obs=obs)
    _, state, update, act, value = build(cfg)
    vec = VecEnv(args.env, args.num_envs, lambda i, e: envs.train_seed(args.seed, i, e), args.view, fast=fast,
                 obs=obs)
    collector = RolloutCollector(vec, act, value, cfg.ppo.num_steps, cfg.ppo.recurrence, cfg.net.memory,
                                 cfg.ppo.gamma, jax.random.key(args.seed))
    return state, update, collector, args.num_envs * cfg.ppo.num_steps


def train_frames_per_s(args: Args, fast: bool, overlap: bool) -> float:
    """The training loop's collect/update cycle, minus evaluation and checkpoints."""
    import jax

    from jaxhrl.rl.pipeline import training_steps

    state, update, collector, frames_per_update = _ppo(args, fast)
    key = jax.random.key(args.seed + 1)
    steps = training_steps(state, collector, update, lambda i: jax.random.fold_in(key, i), overlap=overlap)
    jax.block_until_ready(next(steps))  # warm-up: compiles
    start = time.perf_counter()
    for _ in range(args.train_updates):
        state, metrics = next(steps)
    jax.block_until_ready(metrics)
    return args.train_updates * frames_per_update / (time.perf_counter() - start)


def learner_frames_per_s(args: Args, obs: str = "view") -> float:
    """The jitted PPO update alone, repeated on one collected rollout: the rate no host loop on
    these cores can beat, however well it overlaps (its inverse plus the env's is the sequential
    loop's time per frame)."""
    import jax

    state, update, collector, frames_per_update = _ppo(args, fast=True, obs=obs)
    rollout = collector.collect(state.params)
    key = jax.random.key(args.seed + 1)
    state, metrics = update(state, rollout, key)  # warm-up: compiles
    jax.block_until_ready(metrics)
    start = time.perf_counter()
    for i in range(args.train_updates):
        state, metrics = update(state, rollout, jax.random.fold_in(key, i))
    jax.block_until_ready(metrics)
    return args.train_updates * frames_per_update / (time.perf_counter() - start)


def reset_ms(args: Args, fast: bool) -> float:
    """Milliseconds per reset (new level + first observation) of one env."""
    from jaxhrl.env.vecenv import VecEnv

    vec = VecEnv(args.env, 1, lambda i, e: envs.train_seed(args.seed, i, e), args.view, fast=fast)
    resets, start = 0, time.perf_counter()
    while time.perf_counter() - start < args.env_seconds / 4:
        vec.reset()
        resets += 1
    return 1000 * (time.perf_counter() - start) / resets


MEASUREMENTS = {
    # name: (what, function of args)
    "minigrid_env_steps_per_s": lambda a: env_only_steps_per_s(a, fast=False),
    "fast_env_steps_per_s": lambda a: env_only_steps_per_s(a, fast=True),
    "minigrid_train_frames_per_s": lambda a: train_frames_per_s(a, fast=False, overlap=False),
    "train_frames_per_s": lambda a: train_frames_per_s(a, fast=True, overlap=False),
    "overlap_train_frames_per_s": lambda a: train_frames_per_s(a, fast=True, overlap=True),
    "learner_frames_per_s": learner_frames_per_s,
    "bow_film_learner_frames_per_s": lambda a: learner_frames_per_s(
        dataclasses.replace(a, net=dataclasses.replace(a.net, arch="bow_film"))),
    "grid_learner_frames_per_s": lambda a: learner_frames_per_s(dataclasses.replace(a, **GRID_SKILL), obs="grid"),
    "grid_plan_learner_frames_per_s": lambda a: learner_frames_per_s(dataclasses.replace(
        a, **{**GRID_SKILL, "net": dataclasses.replace(GRID_SKILL["net"], plan_steps=64)}), obs="grid"),
    "minigrid_reset_ms": lambda a: reset_ms(a, fast=False),
    "fast_reset_ms": lambda a: reset_ms(a, fast=True),
}


def main(argv=None) -> dict:
    args = cli.parse(Args, argv, description=__doc__)
    try:
        envs.check_env_id(args.env)
    except ValueError as err:
        cli.fail(str(err))
    if args.view < 3 or args.view % 2 == 0 or args.num_envs <= 0 or args.repeats <= 0 or args.train_updates <= 0:
        cli.fail("--view must be odd >= 3; --num-envs, --repeats and --train-updates positive")
    wall0, cpu0 = time.perf_counter(), time.process_time()
    runs = {name: [] for name in MEASUREMENTS}
    for r in range(args.repeats):  # interleaved, so load changes hit every figure alike
        for name, measure in MEASUREMENTS.items():
            runs[name].append(measure(args))
            print(f"repeat {r}: {name} = {runs[name][-1]:.2f}", flush=True)
    import jax

    med = {name: statistics.median(values) for name, values in runs.items()}
    result = {
        "env": args.env, "view": args.view, "num_envs": args.num_envs, "repeats": args.repeats,
        **{name: round(value, 3) for name, value in med.items()},
        # Headline: training (default path) against MiniGrid's own env-only rate.
        "env_steps_per_s": round(med["minigrid_env_steps_per_s"], 1),
        "ratio": round(med["train_frames_per_s"] / med["minigrid_env_steps_per_s"], 3),
        "minigrid_train_over_minigrid_env": round(
            med["minigrid_train_frames_per_s"] / med["minigrid_env_steps_per_s"], 3),
        "fast_obs_speedup": round(med["fast_env_steps_per_s"] / med["minigrid_env_steps_per_s"], 2),
        "train_over_fast_env": round(med["train_frames_per_s"] / med["fast_env_steps_per_s"], 3),
        "overlap_train_over_fast_env": round(med["overlap_train_frames_per_s"] / med["fast_env_steps_per_s"], 3),
        "overlap_speedup": round(med["overlap_train_frames_per_s"] / med["train_frames_per_s"], 2),
        # The learner's own bound, and what a perfect overlap of env and learner would give.
        "overlap_train_over_learner": round(med["overlap_train_frames_per_s"] / med["learner_frames_per_s"], 3),
        "ideal_overlap_frames_per_s": round(min(med["fast_env_steps_per_s"], med["learner_frames_per_s"]), 1),
        "train_speedup_over_minigrid": round(med["train_frames_per_s"] / med["minigrid_train_frames_per_s"], 2),
        "reset_speedup": round(med["minigrid_reset_ms"] / med["fast_reset_ms"], 2),
        "runs": {name: [round(v, 3) for v in values] for name, values in runs.items()},
        "cpu_per_wall": round((time.process_time() - cpu0) / (time.perf_counter() - wall0), 2),
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count(),
        "jax": jax.__version__,
        "python": platform.python_version(),
    }
    print(f"env-only steps/s: minigrid {med['minigrid_env_steps_per_s']:.0f}, fast {med['fast_env_steps_per_s']:.0f} "
          f"({result['fast_obs_speedup']:.1f}x); training frames/s: minigrid obs {med['minigrid_train_frames_per_s']:.0f}, "
          f"fast {med['train_frames_per_s']:.0f}, fast+overlap {med['overlap_train_frames_per_s']:.0f}; "
          f"learner alone {med['learner_frames_per_s']:.0f}")
    cli.print_line(result)
    return result


if __name__ == "__main__":
    main()
