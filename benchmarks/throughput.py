"""Throughput: MiniGrid env-only steps/s vs end-to-end PPO training frames/s, from one run.

Example: python benchmarks/throughput.py --env BabyAI-GoToObj-v0 --view 11
The last line is one JSON object with every figure.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import platform
import statistics
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))  # runnable from a checkout

from jaxhrl import cli, envs  # noqa: E402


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


def env_only_steps_per_s(args: Args) -> float:
    """Random actions through the same VecEnv (same observations, auto-reset) the learner uses."""
    import numpy as np

    from jaxhrl.vecenv import VecEnv

    vec = VecEnv(args.env, args.num_envs, lambda i, e: envs.train_seed(args.seed, i, e), args.view)
    vec.reset()
    rng = np.random.default_rng(args.seed)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < args.env_seconds:
        vec.step(rng.integers(0, 6, args.num_envs))
        steps += args.num_envs
    return steps / (time.perf_counter() - start)


def train_frames_per_s(args: Args) -> dict:
    """Collect + update, exactly the training loop's work minus evaluation and checkpoints."""
    import jax

    from jaxhrl import learners
    from jaxhrl.rollout import RolloutCollector
    from jaxhrl.skill_training import SkillTrainConfig, build
    from jaxhrl.vecenv import VecEnv

    cfg = SkillTrainConfig(skill="goto", run_dir=pathlib.Path("unused"), env=args.env, view=args.view,
                           seed=args.seed, ppo=learners.PPOConfig(num_envs=args.num_envs))
    _, state, update, act, value = build(cfg)
    vec = VecEnv(args.env, args.num_envs, lambda i, e: envs.train_seed(args.seed, i, e), args.view)
    collector = RolloutCollector(vec, act, value, cfg.ppo.num_steps, cfg.ppo.recurrence, cfg.net.memory,
                                 cfg.ppo.gamma, jax.random.key(args.seed))
    key = jax.random.key(args.seed + 1)
    state, _ = update(state, collector.collect(state.params), key)  # warm-up: compiles
    jax.block_until_ready(state)
    collect_s = update_s = 0.0
    for i in range(args.train_updates):
        t0 = time.perf_counter()
        rollout = collector.collect(state.params)
        t1 = time.perf_counter()
        state, metrics = update(state, rollout, jax.random.fold_in(key, i))
        jax.block_until_ready(metrics)
        collect_s += t1 - t0
        update_s += time.perf_counter() - t1
    frames = args.train_updates * args.num_envs * cfg.ppo.num_steps
    return {"train_frames_per_s": frames / (collect_s + update_s), "collect_share": collect_s / (collect_s + update_s),
            "learner_frames_per_s": frames / update_s}


def main(argv=None) -> dict:
    args = cli.parse(Args, argv, description=__doc__)
    try:
        envs.check_env_id(args.env)
    except ValueError as err:
        cli.fail(str(err))
    if args.view < 3 or args.view % 2 == 0 or args.num_envs <= 0 or args.repeats <= 0 or args.train_updates <= 0:
        cli.fail("--view must be odd >= 3; --num-envs, --repeats and --train-updates positive")
    wall0, cpu0 = time.perf_counter(), time.process_time()
    env_rates, train_runs = [], []
    for r in range(args.repeats):
        env_rates.append(env_only_steps_per_s(args))
        train_runs.append(train_frames_per_s(args))
        print(f"repeat {r}: env-only {env_rates[-1]:.0f} steps/s, "
              f"training {train_runs[-1]['train_frames_per_s']:.0f} frames/s "
              f"(collect {train_runs[-1]['collect_share']:.0%} of the time)", flush=True)
    import jax

    env_rate = statistics.median(env_rates)
    train_rate = statistics.median(r["train_frames_per_s"] for r in train_runs)
    result = {
        "env": args.env,
        "view": args.view,
        "num_envs": args.num_envs,
        "repeats": args.repeats,
        "env_steps_per_s": round(env_rate, 1),
        "train_frames_per_s": round(train_rate, 1),
        "ratio": round(train_rate / env_rate, 3),
        "learner_frames_per_s": round(statistics.median(r["learner_frames_per_s"] for r in train_runs), 1),
        "collect_share": round(statistics.median(r["collect_share"] for r in train_runs), 3),
        "env_steps_per_s_runs": [round(x, 1) for x in env_rates],
        "train_frames_per_s_runs": [round(r["train_frames_per_s"], 1) for r in train_runs],
        "cpu_per_wall": round((time.process_time() - cpu0) / (time.perf_counter() - wall0), 2),
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count(),
        "jax": jax.__version__,
        "python": platform.python_version(),
    }
    print(f"MiniGrid env-only: {env_rate:.0f} steps/s; PPO training end to end: {train_rate:.0f} frames/s; "
          f"ratio {result['ratio']:.2f}")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
