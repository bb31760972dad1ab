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
                                      (dataclasses.replace(SMALL, state_ids=4), (22, 22))])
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
