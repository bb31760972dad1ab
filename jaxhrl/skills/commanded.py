"""Commanded-goal evaluation of a skill inside a test level (e.g. GoToImpUnlock).

States come from the BabyAI bot playing the level's own mission for a random number of steps
(guarded: its ``replan`` can loop forever on some GoToImpUnlock seeds); the skill is then given a
random *achievable* goal of its kind and runs from a fresh LSTM state until the goal's verifier
holds, ``max_steps`` pass, or the episode ends. Achievable: the object or door exists and is
reachable without passing a locked door whose key the agent does not hold; for unlock, the
door's key is itself reachable or carried.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxhrl.env import envs, grammar, verifiers, vocab
from jaxhrl.env.bot import BotTimeout, FastBabyAIBot, time_limit
from jaxhrl.env.reachability import achievable_goals
from jaxhrl.nets.actor_critic import ResetLSTM


def _skill_obs(env, view: int):
    grid, vis = env.unwrapped.gen_obs_grid(view)
    return grid.encode(vis)[None]


def run_option(act, params, env, choice: int, memory: int, view: int, max_steps: int, key):
    """Run the skill for ``choice`` from env's current state; (achieved, steps, key)."""
    tokens, mask = vocab.tokenize(grammar.CHOICES[choice].text, max_len=8)
    tokens, mask = tokens[None], mask[None]
    carry = ResetLSTM.initial_carry(1, memory)
    reset, greedy = np.ones(1, bool), jnp.asarray(False)
    for step in range(1, max_steps + 1):
        action, _, _, carry, key = act(params, carry, _skill_obs(env, view), tokens, mask, reset, key, greedy)
        _, _, terminated, truncated, _ = env.step(int(action[0]))
        reset = np.zeros(1, bool)
        if verifiers.achieved(env, choice):
            return True, step, key
        if terminated or truncated:
            break
    return False, step, key


def commanded_success(act, params, skill: str, env_id: str, episodes: int, memory: int, view: int = 11,
                      max_steps: int = 128, max_bot_steps: int = 60, seed: int = 0) -> dict:
    """Success rate and mean steps to success of ``skill`` on random achievable goals."""
    rng = np.random.default_rng(seed)
    env = envs.make_env(env_id, view)
    key = jax.random.key(seed)
    successes, steps, episode_seed, bot_failures = [], [], 0, 0
    while len(successes) < episodes:
        envs.quiet_reset(env, envs.eval_seed(episode_seed))
        episode_seed += 1
        bot = FastBabyAIBot(env)
        ended = False
        try:
            with time_limit(5.0):  # one budget for the whole prefix: the bot can loop in or across replans
                for _ in range(int(rng.integers(0, max_bot_steps))):
                    _, _, term, trunc, _ = env.step(bot.replan())
                    if term or trunc:
                        ended = True
                        break
        except BotTimeout:
            bot_failures += 1  # keep the state reached so far
        except Exception:  # the bot asserts on some states it cannot plan from
            bot_failures += 1
        goals = [] if ended else [g for g in achievable_goals(env, skill) if not verifiers.achieved(env, g)]
        if not goals:
            continue
        ok, n, key = run_option(act, params, env, int(rng.choice(goals)), memory, view, max_steps, key)
        successes.append(ok)
        if ok:
            steps.append(n)
    return {"success_rate": float(np.mean(successes)),
            "mean_steps_to_success": float(np.mean(steps)) if steps else None,
            "bot_failures": bot_failures}
