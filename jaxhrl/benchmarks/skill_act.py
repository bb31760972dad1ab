"""What grouping envs by skill saves: the frozen skills' act step run per skill on its own envs
(`skills.frozen.make_skill_act`, what the planner runs) against all four skills on the whole batch
with each env's own output kept (the earlier way, rebuilt here as the baseline), measured in one
run on the same held-out episodes, played by the bot-oracle planner (a realistic mix of skills).

Both must give the same episodes: the benchmark fails if success, return or options differ.
Reported per mode: frames/s of the whole evaluation, and CPU milliseconds per act call.

Example: python benchmarks/skill_act.py --env BabyAI-GoToImpUnlock-v0 --episodes 32

The last line is one JSON object of all figures.
"""

from __future__ import annotations

import dataclasses
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxhrl.runs import cli


@dataclasses.dataclass(frozen=True)
class SkillActConfig:
    env: str = "BabyAI-GoToImpUnlock-v0"
    """Level (any BabyAI level)."""
    episodes: int = 32
    """Held-out episodes per mode (16 envs at a time; the first 16 are also played once per mode
    beforehand, untimed, so that the timed runs do not compile)."""
    repeats: int = 2
    """Interleaved repeats of each mode (medians are reported)."""


def all_four_act(skills):
    """The baseline: all four skills (one architecture, parameters stacked) on the whole batch."""
    from jaxhrl.nets.actor_critic import ActorCritic
    from jaxhrl.skills import frozen

    network = ActorCritic(skills.net)
    stacked = jax.tree.map(lambda *leaves: jnp.stack(leaves), *skills.params)
    tokens, mask = (jnp.asarray(a) for a in frozen._goal_table())
    skill_of_choice = jnp.asarray(frozen.SKILL_OF_CHOICE)

    @jax.jit
    def act(carry, image, choice, reset, key, greedy):
        carries, logits, _ = jax.vmap(lambda p: network.apply(p, carry, image[None], tokens, mask,
                                                              choice[None].astype(jnp.int32), reset[None]))(stacked)
        rows = jnp.arange(choice.shape[0])
        skill = skill_of_choice[choice]
        key, sample_key = jax.random.split(key)
        own = logits[skill, 0, rows]
        action = jnp.where(greedy, jnp.argmax(own, -1), jax.random.categorical(sample_key, own))
        return action.astype(jnp.int32), jax.tree.map(lambda c: c[skill, rows], carries), key

    return lambda params, carry, image, choice, reset, key, greedy: act(carry, image, choice, reset, key, greedy)


def _timed(act, spent: list):
    def run(*args):
        start = time.process_time()
        out = act(*args)
        jax.block_until_ready(out[0])
        spent.append(time.process_time() - start)
        return out

    return run


def main(args=None) -> dict:
    cfg = cli.parse(SkillActConfig, args, description=__doc__)
    from jaxhrl.env import envs

    try:
        envs.check_env_id(cfg.env)
    except ValueError as err:
        cli.fail(f"--env: {err}")
    if cfg.episodes <= 0 or cfg.repeats <= 0:
        cli.fail("--episodes and --repeats must be positive")
    from jaxhrl.planner.evaluation import bot_planner, evaluate_planner
    from jaxhrl.skills.frozen import load_skills

    skills = load_skills()
    if len({type(p) for p in skills.params}) != 1 or len(set(map(str, jax.tree.map(np.shape, skills.params)))) != 1:
        cli.fail("the baseline stacks the four skills: they must share one architecture")
    acts = {"all_four": all_four_act(skills), "grouped": skills.act}
    figures = {mode: {"fps": [], "act_cpu_ms": []} for mode in acts}
    results = {}
    for act in acts.values():  # compile every batch size first: the timed runs measure steps only
        evaluate_planner(bot_planner(), cfg.env, min(cfg.episodes, 16), dataclasses.replace(skills, act=act), 64, 0.99)
    for _ in range(cfg.repeats):
        for mode, act in acts.items():
            spent: list[float] = []
            timed = dataclasses.replace(skills, act=_timed(act, spent))
            start = time.perf_counter()
            ev = evaluate_planner(bot_planner(), cfg.env, cfg.episodes, timed, 64, 0.99)
            wall = time.perf_counter() - start
            figures[mode]["fps"].append(len(spent) * min(cfg.episodes, 16) / wall)
            figures[mode]["act_cpu_ms"].append(1e3 * float(np.median(spent)))
            results[mode] = {k: ev[k] for k in ("success_rate", "return_mean", "options_mean")}
    if results["grouped"] != results["all_four"]:
        print(f"error: the two modes played different episodes: {results}", file=sys.stderr)
        raise SystemExit(1)
    out = {"env": cfg.env, "episodes": cfg.episodes, "repeats": cfg.repeats, **results["grouped"]}
    for mode, figs in figures.items():
        out[f"{mode}/fps"] = float(np.median(figs["fps"]))
        out[f"{mode}/act_cpu_ms"] = float(np.median(figs["act_cpu_ms"]))
    out["act_speedup"] = out["all_four/act_cpu_ms"] / out["grouped/act_cpu_ms"]
    out["fps_speedup"] = out["grouped/fps"] / out["all_four/fps"]
    cli.print_line(out)
    return out


if __name__ == "__main__":
    main()
