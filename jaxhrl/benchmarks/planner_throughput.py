"""Planner throughput: where a planner run's frames go, against the bound its envs set, per level.

Example: python benchmarks/planner_throughput.py --frames 40000

Measured in one run on each level: env-only steps/s (random actions through the planner's own
env setup: 16 envs, the skills' observation) and reset ms; planner training frames/s with no
teacher and taught by the bot oracle, from the second half of each run (its compiles are done by
then), with the loop's time per part (`planner/timing.py`) also as a fraction of that half's wall
time; held-out evaluation frames/s of the trained pure DQN and of the bot-oracle planner; and the
skills' act step against their training-time forward pass on the same states (CPU ms per frame
of 16 envs, medians). The last line is one JSON object of all figures.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import platform
import tempfile
import time

from jaxhrl.runs import cli

LEVELS = ("BabyAI-GoToImpUnlock-v0", "BabyAI-UnblockPickup-v0", "BabyAI-GoToObjMazeOpen-v0")
NUM_ENVS = 16  # the planner's own (PlannerTrainConfig.num_envs)
OPTION_FRAMES, GAMMA = 64, 0.99  # the planner's max_option_frames and gamma defaults
TRAIN_EVAL_EPISODES = 2  # the training runs' own evaluations are not measured: keep them short


@dataclasses.dataclass(frozen=True)
class PlannerThroughputArgs:
    levels: tuple[str, ...] = LEVELS
    """Levels to measure, each with every figure."""
    frames: int = 40_000
    """Training frames per teacher; a log line at half way and one at the end, whose fps (the
    second half's, compiles done) is reported."""
    eval_episodes: int = 32
    """Held-out episodes per timed evaluation (after an untimed batch of up to 16)."""
    env_seconds: float = 8.0
    """Duration of the env-only measurement (the reset measurement takes a quarter of it)."""
    act_frames: int = 64
    """Frames of states (played by the bot-oracle planner) on which the two act steps are timed."""


def env_only(level: str, skills, seconds: float) -> dict:
    """Random actions through the planner's env setup: the rate no planner loop can beat."""
    import numpy as np

    from jaxhrl.env import envs
    from jaxhrl.env.vecenv import VecEnv

    vec = VecEnv(level, NUM_ENVS, lambda i, e: envs.train_seed(1, i, e), skills.view, obs=skills.obs)
    vec.reset()
    rng = np.random.default_rng(0)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        vec.step(rng.integers(0, 7, NUM_ENVS))  # the skills' 7 actions
        steps += NUM_ENVS
    steps_per_s = steps / (time.perf_counter() - start)
    one = VecEnv(level, 1, lambda i, e: envs.train_seed(1, i, e), skills.view, obs=skills.obs)
    resets, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds / 4:
        one.reset()
        resets += 1
    return {"env_steps_per_s": steps_per_s, "reset_ms": 1e3 * (time.perf_counter() - start) / resets}


def training(level: str, teacher: str, frames: int, run_dir: pathlib.Path) -> dict:
    """fps and the loop's time per part over the second of a run's two log intervals."""
    from jaxhrl.planner.config import PlannerTrainConfig
    from jaxhrl.planner.timing import PARTS
    from jaxhrl.planner.training import train
    from jaxhrl.runs.metrics import read_lines

    train(PlannerTrainConfig(run_dir=run_dir, env=level, teacher=teacher, frames=frames,
                             log_interval=frames // 2, eval_episodes=TRAIN_EVAL_EPISODES, progress=False))
    first, last = read_lines(run_dir / "metrics.jsonl")[-2:]
    # Frames advance by 16 a step, so the interval is what the two lines say, not frames / 2.
    wall = (last["frames"] - first["frames"]) / last["fps"]
    seconds = {part: last[f"time/{part}_s"] for part in PARTS}
    seconds["other"] = max(0.0, wall - sum(seconds.values()))  # the loop's own bookkeeping, untimed
    return {"fps": last["fps"], "interval_frames": last["frames"] - first["frames"], "interval_wall_s": wall,
            "time_s": seconds, "time_fraction": {part: s / wall for part, s in seconds.items()},
            "eval_s": last["time/eval_s"], "success_rate": last["eval/success_rate"]}


def evaluation(choose, level: str, episodes: int, skills) -> dict:
    """Held-out evaluation frames/s of the planner ``choose`` (a fresh one per call)."""
    from jaxhrl.planner.evaluation import evaluate_planner

    def play(n):
        count = {"frames": 0}

        def on_step(runner):
            count["frames"] += runner.vec.num_envs

        start = time.perf_counter()
        ev = evaluate_planner(choose(), level, n, skills, OPTION_FRAMES, GAMMA, on_step=on_step,
                              mask_achieved=True)
        return count["frames"] / (time.perf_counter() - start), ev

    play(min(episodes, NUM_ENVS))  # untimed: compiles the Q network and the skills for these batch sizes
    fps, ev = play(episodes)
    return {"fps": fps, "success_rate": ev["success_rate"]}


def act_cost(level: str, skills, frames: int) -> dict:
    """CPU ms per 16-env frame of the skills' act step and of their training-time forward pass,
    on the same recorded states (every batch size they meet run once untimed first)."""
    import jax
    import numpy as np

    from jaxhrl.env import envs, grammar
    from jaxhrl.env.vecenv import VecEnv
    from jaxhrl.nets.actor_critic import ActorCritic
    from jaxhrl.planner.evaluation import bot_planner
    from jaxhrl.planner.options import OptionRunner
    from jaxhrl.skills import frozen
    from jaxhrl.skills.config import network_config, read_config

    networks = [ActorCritic(network_config(read_config(frozen.DEFAULT_SKILLS_DIR / s)))
                for s in grammar.SKILLS]
    acts = {"act": skills.act, "reference": frozen.make_skill_act(networks, acting=False)}
    states = []

    def record(params, carry, image, choice, reset, key, greedy):
        # Copies: the runner writes its reset flags in place after the call.
        states.append((jax.tree.map(np.array, carry), np.array(image), np.array(choice), np.array(reset),
                       key, greedy))
        return skills.act(params, carry, image, choice, reset, key, greedy)

    vec = VecEnv(level, NUM_ENVS, lambda i, e: envs.train_seed(1, i, e), skills.view, obs=skills.obs)
    runner = OptionRunner(vec, dataclasses.replace(skills, act=record), skills.params, OPTION_FRAMES, GAMMA,
                          jax.random.key(1), mask_achieved=True)
    choose = bot_planner()  # a realistic mix of skills, every one in use
    for _ in range(frames):
        idx = runner.pending()
        if len(idx):
            runner.set_choices(idx, choose(runner, idx))
        runner.step()
    spent = {name: [] for name in acts}
    for timed in (False, True):
        for state in states:
            for name, act in acts.items():  # alternated, so a load change hits both alike
                start = time.process_time()
                jax.block_until_ready(act(skills.params, *state)[0])
                if timed:
                    spent[name].append(1e3 * (time.process_time() - start))
    ms = {name: float(np.median(values)) for name, values in spent.items()}
    return {"act_cpu_ms": ms["act"], "reference_cpu_ms": ms["reference"],
            "speedup": ms["reference"] / ms["act"]}


def measure(level: str, args: PlannerThroughputArgs, skills, tmp: pathlib.Path) -> dict:
    from jaxhrl.planner.evaluation import bot_planner, greedy_dqn
    from jaxhrl.planner.training import load_planner

    out = env_only(level, skills, args.env_seconds)
    out["skill_act"] = act_cost(level, skills, args.act_frames)
    out["train"] = {}
    for teacher in ("none", "bot"):
        out["train"][teacher] = training(level, teacher, args.frames, tmp / f"{teacher}-{level}")
    _, params, q_values = load_planner(tmp / f"none-{level}")
    out["eval"] = {"dqn": evaluation(lambda: greedy_dqn(q_values, params), level, args.eval_episodes, skills),
                   "bot": evaluation(bot_planner, level, args.eval_episodes, skills)}
    bound = out["env_steps_per_s"]
    out["ratios"] = {**{f"train_{t}_over_env": out["train"][t]["fps"] / bound for t in out["train"]},
                     **{f"eval_{p}_over_env": out["eval"][p]["fps"] / bound for p in out["eval"]}}
    return out


def summary(level: str, m: dict) -> str:
    train, ev, act = m["train"], m["eval"], m["skill_act"]
    lines = [f"{level}: env-only {m['env_steps_per_s']:.0f} steps/s, reset {m['reset_ms']:.2f} ms; "
             f"evaluation {ev['dqn']['fps']:.0f} fps DQN, {ev['bot']['fps']:.0f} bot oracle; "
             f"skills act {act['act_cpu_ms']:.1f} CPU ms a frame "
             f"(training-time pass {act['reference_cpu_ms']:.1f})"]
    for teacher, what in (("none", "pure DQN"), ("bot", "bot-taught")):
        parts = ", ".join(f"{p} {f:.0%}" for p, f in train[teacher]["time_fraction"].items())
        lines.append(f"  {what}: {train[teacher]['fps']:.0f} fps "
                     f"({m['ratios'][f'train_{teacher}_over_env']:.3f} of env-only); {parts}")
    return "\n".join(lines)


def main(argv=None) -> dict:
    args = cli.parse(PlannerThroughputArgs, argv, description=__doc__)
    from jaxhrl.env import envs

    if not args.levels or len(set(args.levels)) != len(args.levels):
        cli.fail("--levels must name at least one level, each once")
    for level in args.levels:
        try:
            envs.check_env_id(level)
        except ValueError as err:
            cli.fail(f"--levels: {err}")
    import jax

    from jaxhrl.skills import frozen

    wall0, cpu0, load0 = time.perf_counter(), time.process_time(), os.getloadavg()[0]
    skills = frozen.load_skills()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for level in args.levels:
            results[level] = measure(level, args, skills, pathlib.Path(tmp))
            print(summary(level, results[level]), flush=True)
    return cli.print_line(_rounded({
        "levels": results, "frames": args.frames, "eval_episodes": args.eval_episodes,
        "env_seconds": args.env_seconds, "act_frames": args.act_frames, "num_envs": NUM_ENVS,
        "wall_s": time.perf_counter() - wall0,
        "cpu_per_wall": (time.process_time() - cpu0) / (time.perf_counter() - wall0),
        "load_avg_1m_start": load0, "load_avg_1m_end": os.getloadavg()[0], "cpus": os.cpu_count(),
        "jax": jax.__version__, "python": platform.python_version()}))


def _rounded(value):
    """Floats to 4 decimals (nested too): the figures are timings, not exact."""
    if isinstance(value, float):
        return round(value, 4)
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return value


if __name__ == "__main__":
    main()
