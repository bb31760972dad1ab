"""LLM teacher benchmark: agreement with the BabyAI-bot oracle on states along bot trajectories.

Example: python benchmarks/teacher.py --backends embedded --states 200
States: held-out BabyAI-GoToImpUnlock-v0 episodes (env seeds from 2**31) played by the BabyAI bot
(guarded against its loops); every ``--every``-th step whose oracle (`jaxhrl.bot_oracle.bot_choice`)
has an answer is kept, in trajectory order, as the planner would meet them. Each backend labels
them through `LLMTeacher.observe` (asynchronous, cached, a fresh label file) and is scored on exact
choice, skill, colour and type agreement (a missing or invalid label agrees with nothing), its
invalid-answer rate, latency p50/p95, prompt tokens and cache hit rate. For scale, the same figures
for "the mission text itself as the goal" are printed. The last line is one JSON object.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import sys
import tempfile
import time

import numpy as np

from jaxhrl.env import grammar  # noqa: E402
from jaxhrl.runs import cli


@dataclasses.dataclass(frozen=True)
class Args:
    backends: str = "embedded"
    """Comma-separated: embedded, openai (needs --base-url and --model)."""
    states: int = 200
    """States to label."""
    env_id: str = "BabyAI-GoToImpUnlock-v0"
    every: int = 4
    """Keep every N-th step of a bot trajectory."""
    per_episode: int = 8
    """At most this many states per episode (long, wandering episodes would dominate)."""
    verbose_prompt: bool = False
    """Use the verbose state text instead of the compact one."""
    n_threads: int = 1
    """llama.cpp threads for the embedded backend (1 unless the machine is otherwise idle)."""
    base_url: str = ""
    model: str = ""
    structured: str = "json_schema"
    """openai backend dialect: json_schema, json_object_schema (llama.cpp server), grammar, none."""
    api_key_env: str = "OPENAI_API_KEY"
    timeout: float = 120.0
    """Seconds per request."""


def sample_states(env_id: str, count: int, every: int, per_episode: int):
    """[(env snapshot, oracle choice)] along bot-played held-out episodes."""
    from minigrid.utils.baby_ai_bot import BabyAIBot

    from jaxhrl.env.bot import BotTimeout, time_limit
    from jaxhrl.env.envs import eval_seed, make_env, quiet_reset
    from jaxhrl.teachers.bot import bot_choice

    out, episode, skipped = [], 0, 0
    env = make_env(env_id)
    while len(out) < count:
        quiet_reset(env, eval_seed(episode))
        episode += 1
        bot, kept = BabyAIBot(env), 0
        for step in range(env.max_steps):
            if step % every == 0:
                choice = bot_choice(env)
                if choice is None:
                    skipped += 1
                else:
                    out.append((copy.deepcopy(env), choice))
                    kept += 1
                    if len(out) == count or kept == per_episode:
                        break
            try:
                with time_limit(0.5):  # the bot can loop forever on some seeds
                    action = bot.replan()
            except (BotTimeout, Exception):  # noqa: BLE001  a bot failure ends that episode
                break
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    return out, {"episodes": episode, "oracle_none": skipped}


def agreement(labels: np.ndarray, oracle: np.ndarray) -> dict[str, float]:
    """Exact and per-field agreement; label -1 (none or invalid) agrees with nothing."""
    got = [grammar.CHOICES[i] if i >= 0 else None for i in labels]
    want = [grammar.CHOICES[i] for i in oracle]
    rate = lambda f: float(np.mean([g is not None and f(g) == f(w) for g, w in zip(got, want)]))  # noqa: E731
    return {"exact": float(np.mean(labels == oracle)), "skill": rate(lambda c: c.skill),
            "color": rate(lambda c: c.color), "type": rate(lambda c: c.type)}


def run_backend(name: str, args: Args, states) -> dict:
    from jaxhrl.teachers.cache import LLMConfig, make_llm_teacher, stats_of

    options = {"n_threads": args.n_threads} if name == "embedded" else {
        "base_url": args.base_url, "model": args.model, "structured": args.structured,
        "api_key_env": args.api_key_env}
    config = LLMConfig(compact=not args.verbose_prompt, timeout=args.timeout, queue_size=len(states) + 1)
    with tempfile.TemporaryDirectory() as run_dir:
        teacher = make_llm_teacher(run_dir, name, config, **options)
        start = time.monotonic()
        keys = np.array([teacher.observe(env) for env, _ in states])
        observe_s = (time.monotonic() - start) / len(states)
        while not teacher.drain(timeout=30):
            s = stats_of(teacher)
            print(f"  {name}: {s['labels'] + s['invalid']:.0f}/{s['queued']:.0f} labelled", file=sys.stderr)
        wall = time.monotonic() - start
        labels, _ = teacher.lookup(keys)
        s = stats_of(teacher)
        teacher.close()
    figures = agreement(labels, np.array([c for _, c in states]))
    answered = s["labels"] + s["invalid"]
    figures.update(
        invalid_rate=s["invalid"] / max(1.0, answered), failed=s["failed"], errors=s["errors"],
        timeouts=s["timeouts"], latency_p50=s["latency_p50"], latency_p95=s["latency_p95"],
        prompt_tokens=s["prompt_tokens"], cache_hit_rate=1 - s["queued"] / len(states),
        labels_per_s=answered / wall, observe_ms=1e3 * observe_s, wall_s=wall)
    return figures


def main(argv=None) -> dict:
    args = cli.parse(Args, argv, description=__doc__)
    backends = [b for b in args.backends.split(",") if b]
    unknown = sorted(set(backends) - {"embedded", "openai"})
    if unknown or not backends:
        cli.fail(f"unknown backend {unknown[0] if unknown else '(none)'}; choose from embedded, openai")
    if "openai" in backends and not (args.base_url and args.model):
        cli.fail("the openai backend needs --base-url and --model")
    if min(args.states, args.every, args.per_episode) <= 0:
        cli.fail("--states, --every and --per-episode must be positive")
    states, sampling = sample_states(args.env_id, args.states, args.every, args.per_episode)
    oracle = np.array([c for _, c in states])
    # BabyAI says "go to a red ball" as often as "the": the same goal.
    mission = np.array([-1 if (i := grammar.parse(env.mission.replace(" a ", " the "))) is None else i
                        for env, _ in states])
    result = {"env": args.env_id, "states": len(states), "prompt": "verbose" if args.verbose_prompt else "compact",
              **sampling, "mission_as_goal": agreement(mission, oracle)}
    print(f"{len(states)} states from {sampling['episodes']} episodes; mission-as-goal exact "
          f"{result['mission_as_goal']['exact']:.2f}", file=sys.stderr)
    for name in backends:
        result[name] = run_backend(name, args, states)
        r = result[name]
        print(f"{name:10s} exact {r['exact']:.2f} skill {r['skill']:.2f} color {r['color']:.2f} type "
              f"{r['type']:.2f} invalid {r['invalid_rate']:.2f} p50 {r['latency_p50']:.2f}s p95 "
              f"{r['latency_p95']:.2f}s tokens {r['prompt_tokens']:.0f} hit {r['cache_hit_rate']:.2f}", flush=True)
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
