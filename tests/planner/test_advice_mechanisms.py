"""The Q-filter and the acting network chosen by returns: labels count only where a critic that
never hears the teacher agrees, and the network that earns more plays."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhrl.nets.planner import PlannerNet, PlannerNetConfig
from jaxhrl.planner import dqn, qfilter
from jaxhrl.planner.config import PlannerTrainConfig
from jaxhrl.planner.heads import HeadSelector
from jaxhrl.planner.learner import Learner

TINY = PlannerNetConfig(embed=8, cell=8, goal=16, word_embed=8, hidden=32, grounded=8)


def _batch(rng, b=8, size=(6, 6)):
    grid = rng.integers(0, 3, (b, *size, 6)).astype(np.uint8)
    valid = np.ones((b, 48), bool)
    return dqn.Batch(grid, rng.integers(2, 20, (b, 5)).astype(np.int32), np.ones((b, 5), bool), valid,
                     rng.integers(0, 48, b).astype(np.int32), rng.random(b).astype(np.float32),
                     np.full(b, 0.9, np.float32), grid, valid)


def test_a_label_passes_when_the_critic_rates_it_within_delta_of_its_best():
    q = jnp.array([[0.5, 0.48, 0.1], [0.5, 0.48, 0.1], [0.5, 0.48, 0.1], [0.9, 0.0, 0.95]])
    valid = jnp.array([[True, True, True]] * 3 + [[True, True, False]])  # the last state's best is invalid
    label = jnp.array([1, 2, 1, 0])
    has = jnp.array([True, True, False, True])
    passed = qfilter.label_passes(q, valid, label, has, 0.05)
    assert passed.tolist() == [True, False, False, True]  # no label, no pass; the invalid 0.95 is no rival


def test_a_flat_started_critic_rates_every_choice_alike_so_every_label_passes():
    net = PlannerNet(TINY)
    state = qfilter.flat_start(dqn.init_dqn_state(net, dqn.DQNConfig(), (6, 6, 6), jax.random.key(0)))
    batch = _batch(np.random.default_rng(0))
    for params in (state.params, state.target_params):
        q = net.apply(params, batch.grid, batch.tokens, batch.mask)
        np.testing.assert_array_equal(np.asarray(q), 0.0)
    label = np.arange(8, dtype=np.int32)
    assert bool(qfilter.label_passes(q, batch.valid, label, np.ones(8, bool), 0.0).all())


def test_the_critic_learns_as_with_no_teacher_and_only_passing_labels_reach_the_taught_network():
    net, cfg = PlannerNet(TINY), dqn.DQNConfig()
    batch = _batch(np.random.default_rng(1))
    label, has = np.full(8, 3, np.int32), np.ones(8, bool)
    fresh = lambda k: dqn.init_dqn_state(net, cfg, (6, 6, 6), jax.random.key(k))  # noqa: E731
    filtered = qfilter.make_filtered_update(net, cfg, delta=0.05)
    plain = dqn.make_dqn_update(net, cfg)
    critic = qfilter.flat_start(fresh(1))
    q_critic = net.apply(critic.params, batch.grid, batch.tokens, batch.mask)
    passed = qfilter.label_passes(q_critic, batch.valid, label, has, 0.05)
    want_critic, _ = plain(qfilter.flat_start(fresh(1)), batch, label, np.zeros(8, bool), 0.0, False, 0.0)
    want_state, _ = plain(fresh(0), batch, label, passed, 0.1, False, 1.0)
    state, critic, metrics = filtered(fresh(0), critic, batch, label, has, 0.1, False, 1.0, np.full(8, 3, np.int32))
    jax.tree.map(np.testing.assert_array_equal, critic.params, want_critic.params)
    jax.tree.map(np.testing.assert_array_equal, state.params, want_state.params)
    assert float(metrics["filter_labelled"]) == 8 and float(metrics["filter_right"]) == 8
    assert float(metrics["filter_passed"]) == float(metrics["filter_right_passed"]) == float(passed.sum())


def test_pass_rates_divide_the_mean_counts_and_say_none_without_labels():
    line = {"loss/filter_labelled": 4.0, "loss/filter_passed": 1.0, "loss/filter_right": 2.0,
            "loss/filter_right_passed": 1.0, "loss/filter_wrong": 0.0, "loss/filter_wrong_passed": 0.0}
    assert qfilter.pass_rates(line) == {"filter/pass_rate": 0.25, "filter/right_pass_rate": 0.5,
                                        "filter/wrong_pass_rate": None}


@pytest.mark.parametrize("advice", ["q-filter", "select"])
def test_a_checkpoint_round_trip_keeps_the_critic(advice):
    cfg = PlannerTrainConfig(env="BabyAI-GoToObj-v0", advice=advice, net=TINY)
    learner = Learner(cfg)
    saved = learner.to_save()
    assert isinstance(saved, tuple) and len(saved) == 2
    other = Learner(cfg)
    other.restore(saved)
    assert other.critic is saved[1] and other.state is saved[0]
    plain = Learner(PlannerTrainConfig(env="BabyAI-GoToObj-v0", net=TINY))
    assert plain.critic is None and plain.to_save() is plain.state


def test_the_network_with_more_recent_successes_plays_and_each_keeps_its_share():
    selector = HeadSelector(num_envs=4, seed=0, window=50, min_share=0.2, min_episodes=5)
    assert selector.best() == 0  # no evidence yet: the taught network
    for _ in range(400):
        for env in range(4):
            head = selector.head[env]
            selector.episode_ended(env, head == 1)  # only the critic succeeds
    stats = selector.pop_stats()
    assert selector.best() == 1 and stats["select/eval_head"] == 1.0
    assert 0.7 < stats["select/critic_share"] < 0.9  # best 60 % of the time, plus half the uniform 40 %
    assert stats["select/taught_success"] == 0.0 and stats["select/critic_success"] == 1.0
    again = HeadSelector(num_envs=4, seed=0, window=50, min_share=0.2, min_episodes=5)
    again.restore(selector.state())
    assert again.best() == 1 and again.head.tolist() == selector.head.tolist()
    assert again.rng.random() == selector.rng.random()


def test_a_third_head_plays_when_its_episodes_score_best_and_each_keeps_its_share():
    selector = HeadSelector(num_envs=4, seed=0, window=50, min_share=0.2, min_episodes=5, aligned=True, heads=3)
    scores = (0.5, 0.6, 0.9)  # taught, critic, imitation
    for _ in range(400):
        for env in range(4):
            selector.episode_ended(env, scores[selector.head[env]])
    stats = selector.pop_stats()
    assert selector.best() == 2 and stats["select/eval_head"] == 2.0
    # best 60 % of the time, plus a third of the uniform 40 % each
    assert 0.65 < stats["select/imitation_share"] < 0.8 and 0.08 < stats["select/critic_share"] < 0.2
    assert [stats[f"select/{h}_success"] for h in ("taught", "critic", "imitation")] == pytest.approx(scores)
    two = HeadSelector(num_envs=4, seed=0, window=50, min_share=0.2, min_episodes=5)
    assert "select/imitation_share" not in two.pop_stats()


def test_a_third_head_kept_from_playing_gets_its_exploration_share_and_is_still_chosen_to_evaluate():
    selector = HeadSelector(num_envs=4, seed=0, window=50, min_share=0.2, min_episodes=5, aligned=True, heads=3,
                            playing=2)
    scores = (0.5, 0.6, 0.9)  # taught, critic, imitation
    for _ in range(400):
        for env in range(4):
            selector.episode_ended(env, scores[selector.head[env]])
    stats = selector.pop_stats()
    assert selector.best() == 2 and stats["select/eval_head"] == 2.0  # evaluation: the best of all three
    assert selector.best(2) == 1  # training: the better of the two that play
    # the critic plays 60 % of the time plus its third of the uniform 40 %; the imitation head its third only
    assert 0.1 < stats["select/imitation_share"] < 0.17 and 0.65 < stats["select/critic_share"] < 0.8


def test_aligned_windows_judge_both_heads_by_the_same_stretch_of_training():
    def play(selector, phases):
        for episodes, score in phases:  # score(head) of every episode in the phase
            for _ in range(episodes):
                for env in range(4):
                    selector.episode_ended(env, score(selector.head[env]))

    # The taught head is a little behind early, then well ahead; the critic won the early windows,
    # so it plays most episodes, and the taught head's own last 50 go back to the early phase.
    phases = [(60, lambda h: 0.15 + 0.1 * h), (25, lambda h: 0.8 - 0.3 * h)]
    own, aligned = (HeadSelector(num_envs=4, seed=0, window=50, min_share=0.2, min_episodes=5, aligned=a)
                    for a in (False, True))
    play(own, phases)
    play(aligned, phases)
    assert own.best() == 1 and aligned.best() == 0
    again = HeadSelector(num_envs=4, seed=0, window=50, min_share=0.2, min_episodes=5, aligned=True)
    again.restore(aligned.state())
    assert again.best() == 0 and list(again.recent) == list(aligned.recent)


def test_probe_envs_take_the_heads_in_turn_and_their_greedy_scores_alone_choose_the_evaluated_head():
    selector = HeadSelector(num_envs=4, seed=0, window=50, min_share=0.2, min_episodes=5, aligned=True, heads=3,
                            playing=2, probes=1, min_probes=3, probe_window=10)
    assert selector.is_probe(0) and not selector.is_probe(1)
    training = (0.5, 0.45, 0.4)  # mostly exploration: the imitation head looks worst
    greedy = (0.3, 0.4, 0.9)  # played greedily it is the best
    heads_of_probes = []
    for _ in range(200):
        for env in range(4):
            if env == 0:
                heads_of_probes.append(int(selector.head[0]))
            selector.episode_ended(env, (greedy if env == 0 else training)[selector.head[env]])
        if len(heads_of_probes) == 6:
            assert heads_of_probes == [0, 1, 2, 0, 1, 2]
            assert selector.best() == 0  # two probe episodes a head: the training windows decide
    stats = selector.pop_stats()
    assert selector.best() == 2 and stats["select/eval_head"] == 2.0
    assert selector.best(2) == 0  # training still plays by the training episodes' scores
    assert [stats[f"select/{h}_success"] for h in ("taught", "critic", "imitation")] == pytest.approx(training)
    assert [stats[f"select/{h}_probe"] for h in ("taught", "critic", "imitation")] == pytest.approx(greedy)
    # 200 of the 800 episodes were probes, not counted in the training shares
    assert 0.1 < stats["select/imitation_share"] < 0.17
    again = HeadSelector(num_envs=4, seed=0, window=50, min_share=0.2, min_episodes=5, aligned=True, heads=3,
                         playing=2, probes=1, min_probes=3, probe_window=10)
    again.restore(selector.state())
    assert again.best() == 2 and [list(r) for r in again.probe_results] == [list(r) for r in selector.probe_results]
    assert again.probe_turn == selector.probe_turn and again.probe_results[0].maxlen == 10


def test_an_env_given_no_epsilon_takes_its_greedy_choice_and_the_others_explore():
    from jaxhrl.planner.training import _choose

    greedy = np.full(64, 7), np.ones((64, 48), bool)
    eps = np.where(np.arange(64) < 2, 0.0, 1.0)  # two probe envs, the rest exploring every decision
    choices = _choose(None, np.arange(64), None, None, eps, np.random.default_rng(0), False, None, greedy)
    assert (choices[:2] == 7).all() and (choices[2:] != 7).sum() > 50
