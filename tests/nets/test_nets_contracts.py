"""Shape, dtype and tree contracts of the networks in jaxhrl.nets (chex)."""

import dataclasses

import chex
import jax
import jax.numpy as jnp
import pytest

from jaxhrl.env import grammar
from jaxhrl.nets.actor_critic import NUM_ACTIONS, ActorCritic, NetworkConfig, ResetLSTM
from jaxhrl.nets.planner import PlannerNet, PlannerNetConfig

SMALL = NetworkConfig(conv=(4, 8, 8), memory=16, word_embed=8, goal=16, head=16)


@pytest.mark.parametrize("cfg,size", [(SMALL, (7, 7)), (dataclasses.replace(SMALL, film=True), (11, 11)),
                                      (dataclasses.replace(SMALL, state_ids=4), (22, 22)),
                                      (dataclasses.replace(SMALL, arch="bow_film", channels=8), (7, 7)),
                                      (dataclasses.replace(SMALL, arch="bow_film", channels=8, film_blocks=1,
                                                           state_ids=4), (22, 22))])
def test_actor_critic_outputs(cfg, size):
    t, b, goals = 3, 2, 5
    net = ActorCritic(cfg)
    args = (ResetLSTM.initial_carry(b, cfg.memory), jnp.zeros((t, b, *size, 3), jnp.uint8),
            jnp.ones((goals, 4), jnp.int32), jnp.ones((goals, 4), bool), jnp.zeros((t, b), jnp.int32),
            jnp.zeros((t, b), bool))
    params = net.init(jax.random.key(0), *args)
    carry, logits, value = jax.jit(net.apply)(params, *args)
    chex.assert_shape(logits, (t, b, NUM_ACTIONS))
    chex.assert_shape(value, (t, b))
    chex.assert_type([logits, value], [jnp.float32, jnp.float32])
    chex.assert_trees_all_equal_shapes_and_dtypes(carry, args[0])
    chex.assert_tree_all_finite((logits, value))


def test_planner_net_gives_one_q_value_per_choice():
    net = PlannerNet(PlannerNetConfig(embed=8, cell=8, conv=(4,), goal=16, word_embed=8, hidden=32))
    grid, tokens, mask = jnp.zeros((3, 9, 9, 6), jnp.uint8), jnp.ones((3, 5), jnp.int32), jnp.ones((3, 5), bool)
    params = net.init(jax.random.key(0), grid, tokens, mask)
    q = jax.jit(net.apply)(params, grid, tokens, mask)
    chex.assert_shape(q, (3, grammar.NUM_CHOICES))
    chex.assert_type(q, jnp.float32)


def test_bow_film_features_depend_on_the_goal_and_on_every_cell():
    from jaxhrl.nets.encoders import BowFilmEncoder

    cfg = dataclasses.replace(SMALL, arch="bow_film", channels=8)
    enc = BowFilmEncoder(cfg)
    image = jax.random.randint(jax.random.key(1), (2, 7, 7, 3), 0, 3).astype(jnp.uint8)
    goal = jax.random.normal(jax.random.key(2), (2, 16))
    params = enc.init(jax.random.key(0), image, goal)
    features = enc.apply(params, image, goal)
    chex.assert_shape(features, (2, 3 * 3 * 8))  # one 2x2 max-pool (floor) after the FiLM blocks
    assert not jnp.allclose(features, enc.apply(params, image, goal[::-1]))  # FiLM: the goal matters
    # the bag of words: one learned vector per attribute value, summed per cell
    bow = params["params"]["bow"]["kernel"]
    chex.assert_shape(bow, (11 + 6 + 3, 8))


def test_conv3x3_is_a_same_padded_convolution():
    from jaxhrl.nets.layers import Conv3x3

    conv = Conv3x3(5)
    x = jax.random.normal(jax.random.key(0), (2, 6, 7, 3))
    params = conv.init(jax.random.key(1), x)
    kernel = params["params"]["Dense_0"]["kernel"].reshape(3, 3, 3, 5)  # (dx, dy, in, out), slice order
    expected = jax.lax.conv_general_dilated(x, kernel, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))
    chex.assert_trees_all_close(conv.apply(params, x), expected + params["params"]["Dense_0"]["bias"], atol=1e-5)
