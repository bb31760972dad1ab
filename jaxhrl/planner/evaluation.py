"""Held-out evaluation of any planner over options, and the planners that need no learning.

A planner is a function ``choose(runner, idx) -> choices`` for the envs ``idx`` of an
`OptionRunner` that wait for a decision (their envs are in the decision state).
"""

from __future__ import annotations

import jax
import numpy as np

from jaxhrl.env import envs, grammar, vocab
from jaxhrl.env.vecenv import VecEnv
from jaxhrl.planner.options import OptionRunner
from jaxhrl.teachers import bot as bot_oracle


def evaluate_planner(choose, env_id: str, episodes: int, skills, max_option_frames: int, gamma: float,
                     max_parallel: int = 16, key=None, on_step=None, fast: bool = True,
                     mask_achieved: bool = False, oracle_agreement: bool = False) -> dict:
    """Episodes with seeds ``eval_seed(0 .. episodes-1)`` (env k plays episodes k, k+E, ...).

    Returns success_rate, return_mean, options_mean (options per episode) and
    subgoal_rate (fraction of options whose verifier fired), and per skill the options an
    episode and their subgoal rate (options_by_skill, subgoal_rate_by_skill: which skill's
    options fail, for the skills the planner used). ``on_step(runner)`` is called
    after every frame (the GIF writer uses it). ``oracle_agreement`` adds the fraction of
    decisions where the planner chose what the bot oracle would (exact choice, and the same
    skill), over the decisions the oracle answers."""
    width = min(episodes, max_parallel)
    vec = VecEnv(env_id, width, lambda i, e: envs.eval_seed(i + e * width), skills.view, fast=fast,
                 keep_final_grids=True, obs=skills.obs)
    runner = OptionRunner(vec, skills, skills.params, max_option_frames, gamma,
                          jax.random.key(0) if key is None else key, mask_achieved=mask_achieved)
    results, achieved, agree = {}, [], []
    by_skill: dict[str, list[bool]] = {}  # skill -> achieved, per option it ran in a counted episode
    current = [[] for _ in range(width)]  # (skill, achieved) of each env's options this episode
    while len(results) < episodes:
        idx = runner.pending()
        if len(idx):
            choices = choose(runner, idx)
            if oracle_agreement:
                agree += _oracle_agreement(runner, idx, choices)
            runner.set_choices(idx, choices)
        episode_ids = (vec.episodes - 1) * width + np.arange(width)
        for end in runner.step():
            achieved.append(end.achieved)
            current[end.env].append((grammar.CHOICES[end.choice].skill, end.achieved))
            if end.terminated or end.truncated:
                ep = int(episode_ids[end.env])
                if ep < episodes:
                    results[ep] = (end.success, end.episode_return, len(current[end.env]))
                    for skill, hit in current[end.env]:
                        by_skill.setdefault(skill, []).append(hit)
                current[end.env] = []
        if on_step is not None:
            on_step(runner)
    values = [results[e] for e in range(episodes)]
    out = {
        "success_rate": float(np.mean([v[0] for v in values])),
        "return_mean": float(np.mean([v[1] for v in values])),
        "options_mean": float(np.mean([v[2] for v in values])),
        "subgoal_rate": float(np.mean(achieved)) if achieved else 0.0,
        "options_by_skill": {k: len(v) / episodes for k, v in sorted(by_skill.items())},
        "subgoal_rate_by_skill": {k: float(np.mean(v)) for k, v in sorted(by_skill.items())},
    }
    if oracle_agreement:
        out["oracle_agreement"] = float(np.mean([a[0] for a in agree])) if agree else 0.0
        out["oracle_skill_agreement"] = float(np.mean([a[1] for a in agree])) if agree else 0.0
    return out


def _oracle_agreement(runner, idx, choices) -> list[tuple[bool, bool]]:
    """(same choice, same skill) as the bot oracle, for each decision it answers."""
    out = []
    for i, choice in zip(idx, choices):
        want = bot_oracle.bot_choice(runner.vec.envs[i])
        if want is not None:
            got, wanted = grammar.CHOICES[int(choice)], grammar.CHOICES[want]
            out.append((int(choice) == want, got.skill == wanted.skill))
    return out


def decision_inputs(runner, mask_absent: bool = True, idx=None):
    """(grid, tokens, mask, valid): a planner network's inputs for the envs ``idx`` of ``runner``
    (None: all of them)."""
    obs = runner.observations(np.arange(runner.vec.num_envs) if idx is None else idx)
    tokens, mask = vocab.trim(obs.tokens, obs.mask)
    return obs.grid, tokens, mask, obs.valid if mask_absent else np.ones_like(obs.valid)


def decision_rows(idx) -> np.ndarray:
    """The envs ``idx`` padded (by repeating the first) to a power of two of at least 2 rows, so
    that the Q network compiles for a handful of batch sizes. Each row's Q-values do not depend
    on the other rows of a batch of two or more (a single row takes a matrix-vector kernel of
    its own, whose sums round differently), so padded choices are exactly the whole batch's."""
    idx = np.asarray(idx)
    size = max(2, 1 << (len(idx) - 1).bit_length())
    return np.concatenate([idx, np.full(size - len(idx), idx[0])])


def greedy_choices(runner, q_values, params, mask_absent: bool = True, idx=None):
    """([n] greedy choices, [n, 48] valid choices) for the envs ``idx`` of ``runner`` (None: all).
    A ``q_values`` with a ``greedy`` method (a rule that keeps state per env and episode,
    `budget.EpisodeBudget`) chooses by it."""
    n = runner.vec.num_envs if idx is None else len(idx)
    if hasattr(q_values, "greedy"):
        return q_values.greedy(runner, params, np.arange(n) if idx is None else np.asarray(idx), mask_absent)
    rows = decision_rows(np.arange(runner.vec.num_envs) if idx is None else idx)
    grid, tokens, mask, valid = decision_inputs(runner, mask_absent, rows)
    return np.asarray(q_values(params, grid, tokens, mask, valid)).argmax(-1)[:n], valid[:n]


def greedy_dqn(q_values, params, mask_absent: bool = True):
    """The DQN planner's greedy ``choose``."""

    def choose(runner, idx):
        return greedy_choices(runner, q_values, params, mask_absent, idx)[0]

    return choose


def bot_planner():
    """The BabyAI-bot oracle as a planner. Where the bot gives no mappable answer (done, failed,
    timed out) the env keeps its previous choice; at an episode's start it falls back to the
    nearest useful door, and to choice 0 if there is none."""
    previous: dict[int, int] = {}

    def choose(runner, idx):
        out = []
        for i in idx:
            env = runner.vec.envs[i]
            choice = bot_oracle.bot_choice(env)
            if choice is None:
                first = env.step_count == 0
                choice = (bot_oracle.nearest_useful_door(env) if first else previous.get(int(i))) or 0
            previous[int(i)] = choice
            out.append(choice)
        return np.array(out, np.int32)

    return choose


def teacher_planner(teacher, timeout: float | None = None):
    """A teacher (LLM, human) as the planner, asked at every decision (blocking); no answer keeps
    the previous choice (choice 0 at the start)."""
    previous: dict[int, int] = {}

    def choose(runner, idx):
        out = []
        for i in idx:
            choice = teacher.ask(runner.vec.envs[i], timeout)
            choice = previous.get(int(i), 0) if choice is None else choice
            previous[int(i)] = choice
            out.append(choice)
        return np.array(out, np.int32)

    return choose
