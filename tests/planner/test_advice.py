"""The advisor: a network that learns the teacher's labels and steers only exploration."""

import dataclasses

import jax
import numpy as np
import pytest

from jaxhrl.nets.planner import PlannerNet, PlannerNetConfig
from jaxhrl.planner import advice, dqn, learner, teaching, training
from jaxhrl.planner.config import PlannerTrainConfig
from jaxhrl.runs.checkpoint import Checkpointer

TINY = PlannerNetConfig(embed=8, cell=8, goal=16, word_embed=8, hidden=32)


def _batch(rng, b=16, size=(6, 6)):
    grid = rng.integers(0, 3, (b, *size, 6)).astype(np.uint8)
    valid = rng.random((b, 48)) < 0.5
    valid[:, 7] = True
    return dqn.Batch(grid, rng.integers(2, 20, (b, 5)).astype(np.int32), np.ones((b, 5), bool), valid,
                     np.zeros(b, np.int32), np.zeros(b, np.float32), np.zeros(b, np.float32), grid, valid)


def test_the_advice_loss_is_cross_entropy_over_the_valid_choices_of_labelled_states():
    logits = np.log(np.array([[1.0, 2.0, 1.0, 4.0], [1.0, 1.0, 1.0, 1.0], [5.0, 1.0, 1.0, 1.0]], np.float32))
    valid = np.array([[True, True, True, False], [True, True, True, True], [True, True, True, True]])
    label = np.array([1, 0, 2], np.int32)
    has = np.array([True, False, True])  # the second state has no label: left out
    loss, accuracy = advice.advice_loss(logits, valid, label, has)
    # softmax over the valid choices only: 2 / (1 + 2 + 1) for the first, 1 / 8 for the third
    assert float(loss) == pytest.approx((-np.log(0.5) - np.log(1 / 8)) / 2, rel=1e-5)
    assert float(accuracy) == pytest.approx(0.5)  # the first state's label is its likeliest choice
    invalid = advice.advice_loss(logits, valid, np.array([3, 0, 0], np.int32), np.array([True, False, False]))
    assert float(invalid[0]) == 0.0  # a label the state does not allow teaches nothing


def test_the_advisor_learns_the_labels_of_a_fixed_batch():
    rng = np.random.default_rng(1)
    net, batch = PlannerNet(TINY), _batch(rng)
    state = advice.init_advisor(net, (6, 6, 6), jax.random.key(2), 3e-3)
    label = np.array([rng.choice(np.flatnonzero(v)) for v in batch.valid], np.int32)
    update = advice.make_advice_update(net)
    for _ in range(150):
        state, metrics = update(state, batch, label, np.ones(16, bool))
    assert float(metrics["advice_accuracy"]) > 0.9 and float(metrics["advice_loss"]) < 0.5


class _Runner:
    """What `_choose` reads of an OptionRunner: its envs' observations."""

    def __init__(self, batch):
        self.batch, self.vec = batch, type("Vec", (), {"num_envs": len(batch.grid)})()

    def observations(self, idx):
        from jaxhrl.planner.transitions import PlannerObs

        b = self.batch
        return PlannerObs(b.grid[idx], b.tokens[idx], b.mask[idx], b.valid[idx])


def test_exploration_follows_the_advisor_with_its_share_and_never_leaves_the_valid_choices():
    rng = np.random.default_rng(3)
    batch = _batch(rng)
    cfg = PlannerTrainConfig(explore_advice=1.0, net=TINY)
    net = PlannerNet(TINY)
    advisor = learner.Advisor(cfg, net)
    update = advice.make_advice_update(net)
    for _ in range(150):  # every state's label: choice 7
        advisor.state, _ = update(advisor.state, batch, np.full(16, 7, np.int32), np.ones(16, bool))
    q_state = dqn.init_dqn_state(net, dqn.DQNConfig(), (6, 6, 6), jax.random.key(0))
    q_values, idx = dqn.make_q_values(net), np.arange(16)

    def choices(share, seed):
        advisor.share = share
        return training._choose(_Runner(batch), idx, q_values, q_state.params, 1.0, np.random.default_rng(seed),
                                True, advisor)

    advised = np.concatenate([choices(1.0, s) for s in range(5)])
    uniform = np.concatenate([choices(0.0, s) for s in range(5)])
    valid = np.tile(batch.valid, (5, 1))
    assert valid[np.arange(80), advised].all() and valid[np.arange(80), uniform].all()
    assert (advised == 7).mean() > 0.8 and (uniform == 7).mean() < 0.2


def test_a_checkpoint_keeps_the_advisor_beside_the_dqn(tmp_path):
    net = PlannerNet(TINY)
    state = dqn.init_dqn_state(net, dqn.DQNConfig(), (6, 6, 6), jax.random.key(0))
    advisor = advice.init_advisor(net, (6, 6, 6), jax.random.key(1), 1e-3)
    checkpointer = Checkpointer(tmp_path / "checkpoints")
    checkpointer.save(1, (state, advisor), {"frames": 1})
    fresh = (dqn.init_dqn_state(net, dqn.DQNConfig(), (6, 6, 6), jax.random.key(5)),
             advice.init_advisor(net, (6, 6, 6), jax.random.key(6), 1e-3))
    (got, got_advisor), host = checkpointer.restore(fresh)
    for a, b in [(got.params, state.params), (got.target_params, state.target_params), (got_advisor.params, advisor.params)]:
        jax.tree.map(np.testing.assert_array_equal, a, b)
    params = checkpointer.restore_params()  # what evaluation reads: the DQN's
    jax.tree.map(np.testing.assert_array_equal, params, jax.device_get(state.params))
    assert host["frames"] == 1 and dataclasses.is_dataclass(got_advisor)
    checkpointer.close()


def test_the_teacher_is_asked_as_long_as_an_advisor_learns_its_labels():
    quiet = PlannerTrainConfig(advice="direct", bonus=0.0, dqn=dqn.DQNConfig(margin_weight=0.0))
    assert not teaching.teacher_heard(quiet, 0)
    assert teaching.teacher_heard(dataclasses.replace(quiet, explore_advice=0.5), 10**6)
