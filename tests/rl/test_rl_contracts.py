"""Shape, dtype and tree contracts of the pure functions in jaxhrl.rl (chex)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
from conftest import TINY_NET, VIEW, copy_state, random_rollout

from jaxhrl.nets.actor_critic import ActorCritic, ResetLSTM
from jaxhrl.rl import agent, learners
from jaxhrl.rl import imitation as imitation_module

T, N, R = 8, 4, 4  # rollout steps, envs, recurrence (conftest.random_rollout's defaults)


def test_gae_keeps_the_rollout_shape_and_dtype():
    ro = random_rollout(0)
    adv = agent.gae(ro.reward, ro.done, ro.value, ro.last_value, 0.99, 0.95)
    chex.assert_shape(adv, (T, N))
    chex.assert_type(adv, jnp.float32)
    chex.assert_tree_all_finite(adv)


def test_sequences_are_recurrence_by_chunks_times_envs():
    ro = jax.tree.map(jnp.asarray, random_rollout(1))
    seqs = agent.make_sequences(ro, jnp.zeros((T, N)), R)
    sequences = T // R * N
    chex.assert_shape([seqs.image], [(R, sequences, VIEW, VIEW, 3)])
    chex.assert_shape([seqs.action, seqs.reset, seqs.advantage, seqs.log_prob], [(R, sequences)] * 4)
    chex.assert_type([seqs.image, seqs.action, seqs.reset], [jnp.uint8, jnp.int32, jnp.bool_])
    chex.assert_shape(seqs.carry, ((sequences, TINY_NET.memory), (sequences, TINY_NET.memory)))
    half = agent.take_sequences(seqs, jnp.arange(sequences // 2))
    chex.assert_shape(half.action, (R, sequences // 2))


def test_act_and_value_outputs():
    net = ActorCritic(TINY_NET)
    state = agent.init_train_state(net, learners.make_ppo_optimizer(learners.PPOConfig()), VIEW, jax.random.key(0))
    carry = ResetLSTM.initial_carry(N, TINY_NET.memory)
    image = jnp.zeros((N, VIEW, VIEW, 3), jnp.uint8)
    tokens, mask = jnp.ones((N, 4), jnp.int32), jnp.ones((N, 4), bool)
    reset = jnp.ones(N, bool)
    action, log_prob, value, new_carry, key = agent.make_act(net)(state.params, carry, image, tokens, mask,
                                                                  reset, jax.random.key(1), False)
    chex.assert_shape([action, log_prob, value], [(N,)] * 3)
    chex.assert_type([action, log_prob, value], [jnp.int32, jnp.float32, jnp.float32])
    chex.assert_trees_all_equal_shapes_and_dtypes(new_carry, carry)
    chex.assert_shape(agent.make_value(net)(state.params, carry, image, tokens, mask, reset), (N,))


def test_bc_update_keeps_the_train_state_tree():
    ppo = learners.PPOConfig(num_envs=N, num_steps=T, recurrence=R, minibatches=2)
    imitation = imitation_module.ImitationConfig(frames=1, epochs=1, minibatches=2)
    template = agent.init_train_state(ActorCritic(TINY_NET), learners.make_ppo_optimizer(ppo), VIEW,
                                      jax.random.key(0))
    ro = random_rollout(2)
    ro = ro._replace(expert_action=np.where(np.arange(T)[:, None] % 2 == 0, ro.action, -1).astype(np.int32))
    state, metrics = imitation_module.make_bc_update(imitation, ppo)(copy_state(template), ro, jax.random.key(3))
    chex.assert_trees_all_equal_shapes_and_dtypes(state.params, template.params)
    chex.assert_trees_all_equal_shapes_and_dtypes(state.opt_state, template.opt_state)
    chex.assert_rank(list(metrics.values()), [0] * len(metrics))  # means over the minibatch steps
    chex.assert_tree_all_finite(metrics)
