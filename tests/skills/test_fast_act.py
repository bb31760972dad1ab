"""The skills' acting path gives the training-time forward pass's actions, bit for bit."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxhrl.env import envs
from jaxhrl.env.vecenv import VecEnv
from jaxhrl.nets import route_planner
from jaxhrl.nets.actor_critic import ActorCritic
from jaxhrl.planner.evaluation import bot_planner
from jaxhrl.planner.options import OptionRunner
from jaxhrl.skills import frozen
from jaxhrl.skills.config import network_config, read_config


@pytest.fixture(scope="module")
def shipped():
    return frozen.load_skills()


def test_a_settled_relaxation_stops_with_every_distance_of_the_full_one():
    rng = np.random.default_rng(0)
    end = rng.uniform(0.0, 4.0, (3, 9, 7, 2)).astype(np.float32)
    enter = rng.uniform(0.1, 0.6, (3, 9, 7, 2)).astype(np.float32)
    enter[:, 4, :6] = 50.0  # a wall with one gap: routes bend round it
    for steps in (3, 8, 64):
        full = route_planner.relax(end, enter, steps)
        rows = lambda x: np.transpose(x, (1, 2, 0, 3))  # noqa: E731  (the layout settle takes)
        np.testing.assert_array_equal(np.asarray(route_planner.settle(rows(end), rows(enter), steps)),
                                      np.asarray(full))


@pytest.mark.parametrize("level", ["BabyAI-GoToImpUnlock-v0", "BabyAI-UnblockPickup-v0"])
def test_shipped_skills_act_as_their_training_forward_pass_does(shipped, level):
    """Played by the bot-oracle planner (every skill in use), sampled actions from one key: the
    acting path and the training-time forward pass agree on every action of every frame."""
    networks = [ActorCritic(network_config(read_config(frozen.DEFAULT_SKILLS_DIR / s))) for s in
                ("goto", "open", "pickup", "unlock")]
    reference = frozen.make_skill_act(networks, acting=False)
    vec = VecEnv(level, 8, lambda i, e: envs.train_seed(3, i, e), shipped.view, obs=shipped.obs)
    calls = {"frames": 0, "differ": 0}

    def both(params, carry, image, choice, reset, key, greedy):
        want = reference(params, carry, image, choice, reset, key, greedy)
        got = shipped.act(params, carry, image, choice, reset, key, greedy)
        calls["frames"] += 1
        calls["differ"] += int((np.asarray(want[0]) != np.asarray(got[0])).sum())
        np.testing.assert_array_equal(jax.random.key_data(want[2]), jax.random.key_data(got[2]))
        return got

    runner = OptionRunner(vec, dataclasses.replace(shipped, act=both), shipped.params, 64, 0.99, jax.random.key(1),
                          mask_achieved=True)
    choose = bot_planner()
    for _ in range(60):
        idx = runner.pending()
        if len(idx):
            runner.set_choices(idx, choose(runner, idx))
        runner.step()
    assert calls == {"frames": 60, "differ": 0}


def test_looked_up_cells_give_the_computed_logits_bit_for_bit(shipped):
    """The acting network (goal encodings and cell tables made once) and the training-time
    network give identical logits on real states, for batches of 1 to 16 frames."""
    from jaxhrl.nets.actor_critic import encode_goals
    from jaxhrl.nets.grid_encoder import cell_tables

    tokens, mask = (jnp.asarray(a) for a in frozen._goal_table())
    vec = VecEnv("BabyAI-GoToImpUnlock-v0", 16, lambda i, e: envs.train_seed(9, i, e), shipped.view, obs=shipped.obs)
    image = vec.reset().image
    rng = np.random.default_rng(0)
    choice = rng.integers(0, len(frozen.SKILL_OF_CHOICE), 16).astype(np.int32)
    reference, acting = ActorCritic(shipped.net), ActorCritic(shipped.net, acting=True)
    for params in shipped.params:
        goals = encode_goals(shipped.net, params, tokens, mask)
        tables = cell_tables(shipped.net, params, goals)
        for rows in (np.arange(16), np.arange(5, 9), np.arange(2), np.arange(1)):
            want = reference.apply(params, (), image[rows][None], tokens, mask, choice[rows][None],
                                   np.ones((1, len(rows)), bool))[1]
            got = acting.apply(params, (), image[rows][None], tokens, mask, choice[rows][None],
                               np.ones((1, len(rows)), bool), goals[choice[rows]][None], tables)[1]
            np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
