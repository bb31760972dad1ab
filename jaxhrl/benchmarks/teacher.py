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
import os
import sys
import tempfile
import time

import numpy as np

from jaxhrl.env import grammar  # noqa: E402
from jaxhrl.runs import cli
from jaxhrl.teachers.mission import mission_choice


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
    """With --state rooms: the verbose room text instead of the compact one."""
    state: str = "areas"
    """State text: areas (by reachability) or rooms (room by room)."""
    decodes: str = "score,grammar"
    """Comma-separated ways the embedded model answers, each measured: score (rank the candidate
    goals by log-likelihood), grammar (sample under the 48-answer grammar)."""
    candidates: str = "achievable"
    """Goals the score decoder ranks: achievable, present or all."""
    n_threads: int = 1
    """llama.cpp threads for the embedded backend (1 unless the machine is otherwise idle)."""
    model_path: str = ""
    """Embedded backend: a GGUF file to measure instead of SmolLM2-135M from its wheel."""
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


def confusion(labels: np.ndarray, oracle: np.ndarray) -> dict[str, dict[str, int]]:
    """Oracle skill -> label skill (or "none": missing or invalid) -> count."""
    table = {s: dict.fromkeys((*grammar.SKILLS, "none"), 0) for s in grammar.SKILLS}
    for got, want in zip(labels, oracle):
        table[grammar.CHOICES[want].skill][grammar.CHOICES[got].skill if got >= 0 else "none"] += 1
    return table


def confusion_lines(table: dict) -> list[str]:
    cols = (*grammar.SKILLS, "none")
    lines = ["  oracle \\ label " + " ".join(f"{c:>7s}" for c in cols)]
    lines += [f"  {s:>15s} " + " ".join(f"{row[c]:7d}" for c in cols) for s, row in table.items()]
    return lines


def run_backend(name: str, args: Args, states, decode: str = "grammar") -> dict:
    from jaxhrl.teachers.cache import LLMConfig
    from jaxhrl.teachers.base import stats_of
    from jaxhrl.teachers.factory import make_llm_teacher

    options = {"n_threads": args.n_threads, "model_path": args.model_path or None} if name == "embedded" else {
        "base_url": args.base_url, "model": args.model, "structured": args.structured,
        "api_key_env": args.api_key_env}
    config = LLMConfig(compact=not args.verbose_prompt, timeout=args.timeout, queue_size=len(states) + 1,
                       state=args.state, decode=decode, candidates=args.candidates)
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
    oracle = np.array([c for _, c in states])
    figures = agreement(labels, oracle)
    figures["confusion"] = confusion(labels, oracle)
    answered = s["labels"] + s["invalid"]
    figures.update(
        invalid_rate=s["invalid"] / max(1.0, answered), absent=s["absent"], failed=s["failed"], errors=s["errors"],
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
    if args.model_path and not os.path.isfile(args.model_path):
        cli.fail(f"--model-path {args.model_path}: no such file")
    if args.model_path:
        from jaxhrl.teachers import gguf

        try:
            gguf.check(args.model_path)  # llama.cpp would fail only once loading, with a traceback
        except (OSError, gguf.NotGGUF) as err:
            cli.fail(f"--model-path {args.model_path}: {err}")
    if min(args.states, args.every, args.per_episode) <= 0:
        cli.fail("--states, --every and --per-episode must be positive")
    decodes = [d for d in args.decodes.split(",") if d]
    if not decodes or not set(decodes) <= {"score", "grammar"}:
        cli.fail(f"--decodes must be among score, grammar; got {args.decodes!r}")
    if args.state not in ("areas", "rooms") or args.candidates not in ("achievable", "present", "all"):
        cli.fail("--state must be areas or rooms and --candidates achievable, present or all")
    try:
        from jaxhrl.env.envs import check_env_id

        check_env_id(args.env_id)
    except ValueError as err:
        cli.fail(str(err))
    states, sampling = sample_states(args.env_id, args.states, args.every, args.per_episode)
    oracle = np.array([c for _, c in states])
    # What --teacher mission labels every state with: the mission's own goal.
    mission = np.array([-1 if (i := mission_choice(env.mission)) is None else i for env, _ in states])
    prompt_kind = args.state if args.state == "areas" else ("verbose" if args.verbose_prompt else "compact")
    result = {"env": args.env_id, "states": len(states), "prompt": prompt_kind, "candidates": args.candidates,
              **sampling, "mission_as_goal": agreement(mission, oracle)}  # = the mission teacher's
    print(f"{len(states)} states from {sampling['episodes']} episodes; mission-as-goal (--teacher mission) exact "
          f"{result['mission_as_goal']['exact']:.2f}", file=sys.stderr)
    runs = [(f"embedded_{d}", "embedded", d) for d in decodes] if "embedded" in backends else []
    runs += [("openai", "openai", "grammar")] if "openai" in backends else []
    for label, name, decode in runs:
        result[label] = run_backend(name, args, states, decode)
        r = result[label]
        print("\n".join(confusion_lines(r["confusion"])), file=sys.stderr)
        print(f"{label:17s} exact {r['exact']:.2f} skill {r['skill']:.2f} color {r['color']:.2f} type "
              f"{r['type']:.2f} invalid {r['invalid_rate']:.2f} p50 {r['latency_p50']:.2f}s p95 "
              f"{r['latency_p95']:.2f}s tokens {r['prompt_tokens']:.0f} hit {r['cache_hit_rate']:.2f}", flush=True)
    cli.print_line(result)
    return result


if __name__ == "__main__":
    main()
