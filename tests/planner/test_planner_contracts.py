"""Shape, dtype and tree contracts of the planner's pure functions and replay batches (chex)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxhrl.env import grammar
from jaxhrl.nets.planner import PlannerNet, PlannerNetConfig
from jaxhrl.planner import dqn
from jaxhrl.planner.replay import ReplayBuffer
from jaxhrl.planner.transitions import OptionEnd, PlannerObs

NET = PlannerNetConfig(embed=8, cell=8, conv=(4,), goal=16, word_embed=8, hidden=32)
GRID = (6, 6, 6)


def _obs(rng):
    return PlannerObs(rng.integers(0, 3, GRID).astype(np.uint8), np.arange(1, 65, dtype=np.int32) % 7,
                      np.arange(64) < 5, np.ones(grammar.NUM_CHOICES, bool))


def _filled_replay(rng, n=10):
    replay = ReplayBuffer(16, GRID)
    for k in range(n):
        replay.add(OptionEnd(0, _obs(rng), k % 48, 0.5, 0.9, _obs(rng), k == n - 1, False, 3, True, 0.0, False),
                   key=k)
    return replay


def test_replay_batches_have_the_dqn_batch_shapes_and_dtypes():
    rng = np.random.default_rng(0)
    batch, keys = _filled_replay(rng).sample(rng, 8)
    chex.assert_shape([batch.grid, batch.next_grid], [(8, *GRID)] * 2)
    chex.assert_shape([batch.valid, batch.next_valid], [(8, grammar.NUM_CHOICES)] * 2)
    chex.assert_shape([batch.action, batch.reward, batch.discount, keys], [(8,)] * 4)
    chex.assert_equal_shape([batch.tokens, batch.mask])
    chex.assert_type([batch.grid, batch.tokens, batch.mask, batch.action, batch.reward, batch.discount, keys],
                     [np.uint8, np.int32, np.bool_, np.int32, np.float32, np.float32, np.int64])
    assert batch.tokens.shape[1] < 64  # trimmed to a bucketed mission length


def test_dqn_update_keeps_the_state_tree_and_gives_scalar_metrics():
    rng = np.random.default_rng(1)
    net, cfg = PlannerNet(NET), dqn.DQNConfig()
    state = dqn.init_dqn_state(net, cfg, GRID, jax.random.key(0))
    template = jax.tree.map(lambda x: jnp.copy(x) if isinstance(x, jax.Array) else x, state)
    batch, _ = _filled_replay(rng).sample(rng, 8)
    label, has = np.zeros(8, np.int32), np.ones(8, bool)
    new, metrics = dqn.make_dqn_update(net, cfg)(state, batch, label, has, 0.1, False)
    chex.assert_trees_all_equal_shapes_and_dtypes(new.params, template.params)
    chex.assert_trees_all_equal_shapes_and_dtypes(new.target_params, template.target_params)
    chex.assert_trees_all_equal_shapes_and_dtypes(new.opt_state, template.opt_state)
    chex.assert_rank(list(metrics.values()), [0] * len(metrics))
    chex.assert_tree_all_finite(metrics)


def test_q_values_mask_invalid_choices():
    net = PlannerNet(NET)
    state = dqn.init_dqn_state(net, dqn.DQNConfig(), GRID, jax.random.key(0))
    valid = np.zeros((2, grammar.NUM_CHOICES), bool)
    valid[:, 3] = True
    q = dqn.make_q_values(net)(state.params, jnp.zeros((2, *GRID), jnp.uint8), jnp.ones((2, 4), jnp.int32),
                               jnp.ones((2, 4), bool), valid)
    chex.assert_shape(q, (2, grammar.NUM_CHOICES))
    np.testing.assert_array_equal(np.asarray(q).argmax(-1), [3, 3])


def test_a_run_saved_before_the_new_options_loads_as_it_ran(tmp_path):
    import json

    from jaxhrl.planner.config import PlannerTrainConfig
    from jaxhrl.runs import config as run_config

    run_config.save(PlannerTrainConfig(run_dir=tmp_path), tmp_path)
    assert run_config.load(PlannerTrainConfig, tmp_path).net.head == "grounded"  # today's defaults
    data = json.loads((tmp_path / "config.json").read_text())
    del data["mask_achieved"], data["net"]["head"], data["dqn"]["margin_weight"]  # as saved before they existed
    del data["skill_temperature"], data["advice"], data["tiebreak_budget"], data["dqn"]["clip_each_network"]
    del data["tiebreak_relative"]
    (tmp_path / "config.json").write_text(json.dumps(data))
    old = run_config.load(PlannerTrainConfig, tmp_path)
    assert (old.mask_achieved, old.net.head, old.dqn.margin_weight) == (False, "flat", 0.0)
    assert old.skill_temperature == 1.0  # the skills acted as trained, whatever their set says now
    assert old.advice == "direct"  # taught by the bonus and the margin loss, as runs were then
    assert old.tiebreak_budget == 0.0 and not old.dqn.clip_each_network  # one norm over both networks, as then
    assert not old.tiebreak_relative  # delta an amount of Q-value
    assert old.dqn.lr == PlannerTrainConfig().dqn.lr  # every other key as saved
    data.update(advice="tiebreak-select")  # tiebreak-select as it ran before its third head
    del data["select_imitation"], data["imitation_plays"]
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert not run_config.load(PlannerTrainConfig, tmp_path).select_imitation
    data.update(select_imitation=True)  # the third head as it ran before it could be kept from playing
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert run_config.load(PlannerTrainConfig, tmp_path).imitation_plays


def test_a_teacher_is_heard_by_tiebreak_select_by_default_and_no_teacher_means_pure_dqn():
    import dataclasses

    from jaxhrl.planner.config import PlannerTrainConfig

    assert PlannerTrainConfig().advice == "tiebreak-select"
    assert PlannerTrainConfig().select_imitation and not PlannerTrainConfig().imitation_plays
    assert not PlannerTrainConfig(teacher="mission", advice="tiebreak").select_imitation  # no selector to join
    assert PlannerTrainConfig(teacher="none", advice="tiebreak").advice == "direct"  # the default before
    assert PlannerTrainConfig(teacher="none").advice == "direct"  # no prior: the Q-values alone act
    assert dataclasses.replace(PlannerTrainConfig(), teacher="none").advice == "direct"
    assert PlannerTrainConfig(teacher="none", advice="q-filter").advice == "q-filter"  # refused by the program
