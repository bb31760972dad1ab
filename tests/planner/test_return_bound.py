"""The observed returns as a lower bound on the Q-values: what the replay writes back when an
episode ends, and the loss that lifts a Q-value below it."""

import jax
import numpy as np
import pytest

from jaxhrl.env import grammar
from jaxhrl.nets.planner import PlannerNet, PlannerNetConfig
from jaxhrl.planner import dqn
from jaxhrl.planner.replay import NStep, ReplayBuffer, ReturnsToGo
from jaxhrl.planner.transitions import OptionEnd, PlannerObs

NET = PlannerNetConfig(embed=8, cell=8, conv=(4,), goal=16, word_embed=8, hidden=32)
GRID = (6, 6, 6)


def _obs(rng):
    return PlannerObs(rng.integers(0, 3, GRID).astype(np.uint8), np.arange(1, 65, dtype=np.int32) % 7,
                      np.arange(64) < 5, np.ones(grammar.NUM_CHOICES, bool))


def _end(rng, env, reward, discount, terminated=False, truncated=False):
    return OptionEnd(env, _obs(rng), 3, reward, discount, _obs(rng), terminated, truncated, 5, True, 0.0, terminated)


def _play(replay, nstep, ends):
    """The training loop's bookkeeping for ``ends``."""
    returns = ReturnsToGo(replay)
    for end in ends:
        returns.option_ended(end)
        for transition, _ in nstep.add(end):
            returns.stored(end.env, replay.add(transition))
        if end.terminated or end.truncated:
            returns.episode_ended(end.env)
    return returns


@pytest.mark.parametrize("n_step", [1, 2])
def test_each_transition_gets_the_discounted_return_that_followed_it_once_its_episode_ends(n_step):
    rng = np.random.default_rng(0)
    replay = ReplayBuffer(32, GRID)
    # env 0: three options, the last one succeeds; env 1: two options, its episode still running.
    ends = [_end(rng, 0, 0.0, 0.9), _end(rng, 1, 0.2, 0.5), _end(rng, 0, 0.1, 0.8),
            _end(rng, 1, 0.0, 0.5), _end(rng, 0, 0.7, 0.95, terminated=True)]
    _play(replay, NStep(n_step), ends)
    d = replay.data
    env0 = [i for i in range(replay.size) if d["has_ret"][i]]
    # G2 = 0.7; G1 = 0.1 + 0.8 * 0.7; G0 = 0 + 0.9 * G1
    np.testing.assert_allclose(d["ret"][env0], [0.9 * (0.1 + 0.8 * 0.7), 0.1 + 0.8 * 0.7, 0.7], rtol=1e-6)
    assert len(env0) == 3 and replay.size == {1: 5, 2: 4}[n_step]  # n = 2: env 1 has one transition out
    assert not d["has_ret"][[i for i in range(replay.size) if i not in env0]].any()  # env 1 not over yet


def test_a_truncated_episode_bounds_with_its_partial_return_and_a_new_transition_starts_unknown():
    rng = np.random.default_rng(1)
    replay = ReplayBuffer(4, GRID)
    _play(replay, NStep(1), [_end(rng, 0, 0.0, 0.9), _end(rng, 0, 0.3, 0.9, truncated=True)])
    np.testing.assert_allclose(replay.data["ret"][:2], [0.27, 0.3], rtol=1e-6)
    replay.add(_end(rng, 0, 0.0, 0.9))
    assert replay.data["has_ret"][:3].tolist() == [True, True, False]


def test_a_slot_overwritten_before_its_episode_ends_keeps_the_new_transition_unknown():
    rng = np.random.default_rng(2)
    replay = ReplayBuffer(2, GRID)
    # Writes go to slots 0, 1, 0, 1: env 0's first transition (slot 0) is overwritten by env 1's
    # second before env 0's episode ends in slot 1.
    ends = [_end(rng, 0, 0.0, 0.9), _end(rng, 1, 0.0, 0.9), _end(rng, 1, 0.0, 0.9), _end(rng, 0, 1.0, 0.9, True)]
    _play(replay, NStep(1), ends)
    assert replay.data["has_ret"].tolist() == [False, True]
    assert replay.data["ret"][1] == pytest.approx(1.0)


def test_a_replay_file_saved_without_returns_loads_them_as_unknown(tmp_path):
    rng = np.random.default_rng(3)
    replay = ReplayBuffer(8, GRID)
    _play(replay, NStep(1), [_end(rng, 0, 0.0, 0.9), _end(rng, 0, 1.0, 0.9, terminated=True)])
    old = {k: v[:replay.size] for k, v in replay.data.items() if k not in ("ret", "has_ret")}
    np.savez_compressed(tmp_path / "old.npz", cursor=replay.cursor, **old)
    again = ReplayBuffer(8, GRID)
    again.load(tmp_path / "old.npz")
    assert again.size == 2 and not again.data["has_ret"].any()
    np.testing.assert_array_equal(again.data["action"][:2], replay.data["action"][:2])


def _batch(rng, b, ret, has_ret):
    grid = rng.integers(0, 3, (b, *GRID)).astype(np.uint8)
    valid = np.ones((b, grammar.NUM_CHOICES), bool)
    return dqn.Batch(grid, rng.integers(2, 20, (b, 5)).astype(np.int32), np.ones((b, 5), bool), valid,
                     rng.integers(0, 48, b).astype(np.int32), np.zeros(b, np.float32), np.zeros(b, np.float32),
                     grid.copy(), valid, np.asarray(ret, np.float32), np.asarray(has_ret, bool))


def test_the_bound_loss_is_the_mean_squared_shortfall_below_the_known_returns():
    rng = np.random.default_rng(4)
    net = PlannerNet(NET)
    cfg = dqn.DQNConfig(lr=0.0, margin_weight=0.0, return_bound_weight=2.0)
    state = dqn.init_dqn_state(net, cfg, GRID, jax.random.key(0))
    b = 8
    batch = _batch(rng, b, ret=np.linspace(-1.0, 1.0, b), has_ret=np.arange(b) % 3 != 0)
    q = np.asarray(jax.jit(net.apply)(state.params, batch.grid, batch.tokens, batch.mask))
    q_taken = q[np.arange(b), batch.action]
    shortfall = batch.has_ret * np.maximum(batch.ret - q_taken, 0.0)
    label, has = np.zeros(b, np.int32), np.zeros(b, bool)
    _, m = dqn.make_dqn_update(net, cfg)(state, batch, label, has, 0.0, False)
    assert float(m["bound_loss"]) == pytest.approx(float(np.mean(shortfall ** 2)), rel=1e-4)
    assert float(m["bound_active"]) == pytest.approx(float(np.mean(shortfall > 0)))
    assert 0 < float(m["bound_active"]) < 1  # some below their return, some above or unknown
    # reward 0, discount 0: the TD target is 0
    assert float(m["loss"]) == pytest.approx(_huber_mean(q_taken) + 2.0 * float(m["bound_loss"]), rel=1e-4)


def _huber_mean(x, delta=1.0):
    x = np.abs(x)
    return float(np.mean(np.where(x <= delta, 0.5 * x ** 2, delta * (x - 0.5 * delta))))


def test_the_bound_lifts_a_q_value_below_its_return_and_leaves_one_above_it_to_td():
    rng = np.random.default_rng(5)
    net = PlannerNet(NET)
    cfg = dqn.DQNConfig(margin_weight=0.0, return_bound_weight=1.0, lr=1e-2)
    plain = dqn.DQNConfig(margin_weight=0.0, lr=1e-2)
    state = dqn.init_dqn_state(net, cfg, GRID, jax.random.key(1))
    b = 16
    batch = _batch(rng, b, ret=np.full(b, 0.9), has_ret=np.ones(b))  # TD alone pulls every Q towards 0
    label, has = np.zeros(b, np.int32), np.zeros(b, bool)
    apply = jax.jit(net.apply)

    def taken_after(config):
        update, s = dqn.make_dqn_update(net, config), jax.tree.map(np.copy, state)
        for _ in range(60):
            s, _ = update(s, batch, label, has, 0.0, False)
        return np.asarray(apply(s.params, *batch[:3]))[np.arange(b), batch.action]

    bounded, td_only = taken_after(cfg), taken_after(plain)
    assert np.abs(td_only).max() < 0.1  # TD: towards the zero targets
    assert bounded.mean() > 0.3  # the bound: held up towards the returns (the balance of both losses)
