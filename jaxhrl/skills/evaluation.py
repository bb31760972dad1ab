"""Evaluation of a skill policy on held-out episode seeds (never used by training)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxhrl.env import envs, vocab
from jaxhrl.env.vecenv import VecEnv
from jaxhrl.nets.actor_critic import ResetLSTM


def evaluate(act, params, env_id: str, episodes: int, memory: int, view_size: int = 11,
             greedy: bool = False, key=None, max_parallel: int = 64, fast: bool = True,
             obs: str = "view", probes=None, bot_agreement: bool = False) -> dict:
    """Run episodes with seeds ``eval_seed(0 .. episodes-1)``; every run sees the same levels.

    Env k plays episodes k, k + E, k + 2E, ... (E parallel envs), so the result does not depend on
    which env finishes first. ``obs``: the policy's observation, as `VecEnv`'s. Returns
    success_rate, return_mean, length_mean, and for each ``probes`` entry name -> f(env, action)
    -> bool the fraction of episodes in which it held at some step, called just before the env
    takes the action (e.g. "faced the goal", "picked up another object"). With ``bot_agreement``
    the BabyAI bot (`expert.BotExpert`, following the policy's actions) labels every state the
    policy meets, and ``bot_agreement`` is the fraction of labelled steps where the policy's action
    equals the bot's: whether the network can imitate the bot on held-out states.
    """
    probes = probes or {}
    width = min(episodes, max_parallel)
    full_grid = obs != "view"  # the bot then knows the whole region, as the policy sees it
    vec = VecEnv(env_id, width, lambda i, e: envs.eval_seed(i + e * width), view_size, fast=fast, obs=obs)
    obs = vec.reset()
    carry = ResetLSTM.initial_carry(width, memory)
    reset = np.ones(width, bool)
    key = jax.random.key(0) if key is None else key
    greedy = jnp.asarray(greedy)
    returns, lengths, successes = {}, {}, {}
    held = {name: np.zeros(width, bool) for name in probes}  # per env, during its current episode
    seen = {name: {} for name in probes}
    expert = None
    if bot_agreement:
        from jaxhrl.skills.expert import make_expert

        # The expert such a policy imitates: the route expert for the padded whole grid.
        expert = make_expert("route" if obs == "grid" else "bot", vec.envs, 0, vec.cache, knows_region=full_grid)
        expert.fraction = 0.0  # labels only: the policy drives
        agree = labelled = 0
        taken = np.zeros(width, np.int32)
    while len(returns) < episodes:
        episode_ids = (vec.episodes - 1) * width + np.arange(width)  # episode each env is playing
        tokens, mask = vocab.trim(obs.tokens, obs.mask)
        action, _, _, carry, key = act(params, carry, obs.image, tokens, mask, reset, key, greedy)
        action = np.asarray(action)
        if expert is not None:
            label = expert.advise(reset, taken)
            agree += int(((label == action) & (label >= 0)).sum())
            labelled += int((label >= 0).sum())
            taken = action
        for name, probe in probes.items():
            held[name] |= [probe(env, int(a)) for env, a in zip(vec.envs, action)]
        step = vec.step(action)
        ended = step.terminated | step.truncated
        for i in np.flatnonzero(ended):
            ep = int(episode_ids[i])
            if ep < episodes:
                returns[ep] = float(step.episode_return[i])
                lengths[ep] = int(step.episode_length[i])
                successes[ep] = envs.success(step.reward[i], step.terminated[i])
                for name in probes:
                    seen[name][ep] = bool(held[name][i])
            for name in probes:
                held[name][i] = False
        obs, reset = step.obs, ended
    extra = {} if expert is None else {"bot_agreement": agree / max(labelled, 1), "bot_labelled_steps": labelled}
    return {
        "success_rate": float(np.mean(list(successes.values()))),
        "return_mean": float(np.mean(list(returns.values()))),
        "length_mean": float(np.mean(list(lengths.values()))),
        **{name: float(np.mean(list(flags.values()))) for name, flags in seen.items()},
        **extra,
    }
