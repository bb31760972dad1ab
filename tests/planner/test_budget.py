"""Tiebreak with a budget per episode: the prior's choice is taken while its gaps below the best
Q-value, summed over the episode's decisions, stay within the budget; a new episode starts full."""

import types

import jax
import numpy as np

from jaxhrl.planner import dqn, prior
from jaxhrl.planner.budget import EpisodeBudget
from jaxhrl.planner.config import PlannerTrainConfig
from jaxhrl.planner.learner import Learner
from jaxhrl.planner.transitions import PlannerObs
from tests.planner.test_advice_mechanisms import TINY, _batch

BEST = 7  # the choice whose Q-value the tests raise


class _Runner:
    """The envs' side that the rule reads: their decision states and how many episodes each has started."""

    def __init__(self, batch):
        self.obs = PlannerObs(batch.grid, batch.tokens, batch.mask, batch.valid)
        self.vec = types.SimpleNamespace(num_envs=len(batch.grid), episodes=np.ones(len(batch.grid), np.int64))

    def observations(self, idx):
        return PlannerObs(*(part[idx] for part in self.obs))


def _setup(best_value):
    """(net, params with Q = best_value on BEST and 0 elsewhere, the prior's choice per env, runner)."""
    net = prior.PriorQNet(TINY, 0.0)
    state = prior.flat_start(dqn.init_dqn_state(net, dqn.DQNConfig(margin_weight=0.0), (6, 6, 6), jax.random.key(2)))
    params = jax.device_get(state.params)
    last = max(k for k in params["params"]["q"] if k.startswith("Dense_"))
    bias = np.zeros(48, np.float32)
    bias[BEST] = best_value
    params["params"]["q"][last]["bias"] = bias
    batch = _batch(np.random.default_rng(3))
    teacher = np.asarray(net.apply(params, batch.grid, batch.tokens, batch.mask,
                                   method=prior.PriorQNet.prior_logits)).argmax(-1)
    assert (teacher != BEST).all()
    return net, params, teacher, _Runner(batch)


def test_the_budget_is_spent_by_the_gaps_of_the_priors_choices_and_refilled_at_a_new_episode():
    net, params, teacher, runner = _setup(0.03)
    rule = EpisodeBudget(net, 0.05, 0.05)
    idx = np.arange(4)
    first, _ = rule.greedy(runner, params, idx)
    np.testing.assert_array_equal(first, teacher[idx])  # 0.03 below the best: taken, 0.02 left
    second, _ = rule.greedy(runner, params, idx)
    np.testing.assert_array_equal(second, BEST)  # another 0.03 would exceed what is left
    runner.vec.episodes[[1, 3]] += 1  # those envs start new episodes: their budgets are full again
    third, _ = rule.greedy(runner, params, idx)
    np.testing.assert_array_equal(third, np.where(np.isin(idx, [1, 3]), teacher[idx], BEST))
    stats = rule.pop_stats()
    assert stats["tiebreak/followed"] == 6 / 12 and abs(stats["tiebreak/spent"] - 6 * 0.03 / 12) < 1e-6


def test_a_new_runner_starts_full_and_a_restored_one_goes_on_where_it_was():
    net, params, teacher, runner = _setup(0.03)
    rule = EpisodeBudget(net, 0.05, 0.05)
    idx = np.arange(8)
    rule.greedy(runner, params, idx)
    saved = rule.state(runner)
    fresh = _Runner(_batch(np.random.default_rng(3)))
    np.testing.assert_array_equal(rule.greedy(fresh, params, idx)[0], teacher)  # an evaluation's envs: full
    restored = _Runner(_batch(np.random.default_rng(3)))
    other = EpisodeBudget(net, 0.05, 0.05)
    other.restore(restored, saved)
    np.testing.assert_array_equal(other.greedy(restored, params, idx)[0], BEST)  # as the unbroken run would


def test_an_unbounded_budget_chooses_as_plain_tiebreak_and_the_q_function_is_plain_tiebreak():
    for best_value in (0.03, 1.0):
        net, params, teacher, runner = _setup(best_value)
        rule = EpisodeBudget(net, 1e9, 0.05)
        plain = prior.make_tiebreak_values(net, 0.05)
        inputs = (runner.obs.grid, runner.obs.tokens, runner.obs.mask, runner.obs.valid)
        want = np.asarray(plain(params, *inputs)).argmax(-1)
        np.testing.assert_array_equal(np.asarray(rule(params, *inputs)).argmax(-1), want)
        for _ in range(3):
            np.testing.assert_array_equal(rule.greedy(runner, params, np.arange(8))[0], want)


def test_the_learner_acts_by_the_budget_only_when_one_is_set():
    assert isinstance(Learner(PlannerTrainConfig(teacher="mission", tiebreak_budget=0.1)).q_values, EpisodeBudget)
    assert not hasattr(Learner(PlannerTrainConfig(teacher="mission")).q_values, "greedy")


def test_a_relative_budget_rule_counts_ties_as_shares_of_the_best_q_value():
    net, params, teacher, runner = _setup(0.03)  # the teacher's choice 0.03 below a best of 0.03
    np.testing.assert_array_equal(EpisodeBudget(net, 1e9, 0.05).greedy(runner, params, np.arange(8))[0], teacher)
    relative = EpisodeBudget(net, 1e9, 0.05, relative=True)
    np.testing.assert_array_equal(relative.greedy(runner, params, np.arange(8))[0], BEST)
    assert relative.pop_stats()["tiebreak/followed"] == 0.0
