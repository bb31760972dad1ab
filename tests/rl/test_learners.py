import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY_NET, VIEW, copy_state, random_rollout

from jaxhrl.nets.actor_critic import ActorCritic
from jaxhrl.rl import agent, learners

PPO = learners.PPOConfig(num_envs=4, num_steps=8, recurrence=4, minibatches=2, epochs=3)
A2C = learners.A2CConfig(num_envs=4, num_steps=8, recurrence=4)


def python_gae(reward, done, value, last_value, gamma, lam):
    t_max = len(reward)
    adv = np.zeros_like(reward)
    next_adv = np.zeros_like(last_value)
    for t in reversed(range(t_max)):
        next_value = last_value if t == t_max - 1 else value[t + 1]
        delta = reward[t] + gamma * (1 - done[t]) * next_value - value[t]
        next_adv = delta + gamma * lam * (1 - done[t]) * next_adv
        adv[t] = next_adv
    return adv


@pytest.mark.parametrize("jit", [False, True])
@pytest.mark.parametrize("lam", [0.0, 0.95, 1.0])
def test_gae_equals_a_python_loop(jit, lam):
    ro = random_rollout(0, t=12, n=5)
    fn = jax.jit(agent.gae, static_argnums=(4, 5)) if jit else agent.gae
    got = fn(ro.reward, ro.done, ro.value, ro.last_value, 0.9, lam)
    want = python_gae(ro.reward, ro.done, ro.value, ro.last_value, 0.9, lam)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_sequences_replay_chunks_from_their_own_carry():
    x = np.arange(8 * 3).reshape(8, 3)  # [T, N]
    seq = agent.to_sequences(jnp.asarray(x), 4)  # [R, C*N]
    assert seq.shape == (4, 6)
    np.testing.assert_array_equal(seq[:, 0], x[:4, 0])  # chunk 0 of env 0
    np.testing.assert_array_equal(seq[:, 3 + 2], x[4:, 2])  # chunk 1 of env 2


def _setup(kind):
    net = ActorCritic(TINY_NET)
    if kind == "ppo":
        tx, update = learners.make_ppo_optimizer(PPO), learners.make_ppo_update(PPO)
    else:
        tx, update = learners.make_a2c_optimizer(A2C), learners.make_a2c_update(A2C)
    return agent.init_train_state(net, tx, VIEW, jax.random.key(0)), update


@pytest.fixture(scope="module", params=["ppo", "a2c"])
def learner(request):
    template, update = _setup(request.param)
    return request.param, template, update


def test_update_keeps_structure_and_is_finite(learner):
    kind, template, update = learner
    state = copy_state(template)
    new_state, metrics = update(state, random_rollout(1), jax.random.key(3))
    chex.assert_trees_all_equal_shapes_and_dtypes(new_state.params, template.params)
    chex.assert_trees_all_equal_shapes_and_dtypes(new_state.opt_state, template.opt_state)
    chex.assert_tree_all_finite(metrics)
    expected_steps = PPO.epochs * PPO.minibatches if kind == "ppo" else 1
    assert int(new_state.step) == expected_steps
    assert not jax.tree.all(jax.tree.map(np.array_equal, new_state.params, template.params))


def test_update_is_deterministic(learner):
    _, template, update = learner
    ro = random_rollout(2)
    s1, m1 = update(copy_state(template), ro, jax.random.key(5))
    s2, m2 = update(copy_state(template), ro, jax.random.key(5))
    chex.assert_trees_all_equal(s1.params, s2.params)
    chex.assert_trees_all_equal(m1, m2)


def test_update_compiles_once(learner):
    _, template, update = learner
    state = copy_state(template)
    for i in range(3):
        state, _ = update(state, random_rollout(10 + i), jax.random.key(i))
    assert update._cache_size() == 1


def test_ppo_loss_at_the_old_policy_has_ratio_one_and_clips_nothing():
    # With log_prob_old equal to the current policy, ratio == 1 and nothing is clipped.
    template, _ = _setup("ppo")
    ro = random_rollout(4)
    adv = agent.gae(ro.reward, ro.done, ro.value, ro.last_value, PPO.gamma, PPO.gae_lambda)
    seqs = agent.make_sequences(jax.tree.map(jnp.asarray, ro), adv, PPO.recurrence)
    log_prob, _, _ = agent.policy_outputs(template.params, template.apply_fn, seqs, ro.goal_tokens, ro.goal_mask)
    seqs = seqs._replace(log_prob=log_prob)
    _, metrics = learners.ppo_loss(template.params, template.apply_fn, seqs, ro.goal_tokens, ro.goal_mask, PPO)
    assert float(metrics["clip_frac"]) == 0.0
    assert abs(float(metrics["approx_kl"])) < 1e-6
    np.testing.assert_allclose(float(metrics["policy_loss"]), -float(seqs.advantage.mean()), rtol=1e-5)


def test_act_samples_legal_actions_and_greedy_is_argmax(tiny_network):
    template, _ = _setup("ppo")
    act = agent.make_act(tiny_network)
    ro = random_rollout(6)
    carry = jax.tree.map(lambda c: c[0], ro.carry)
    args = (template.params, carry, ro.image[0], ro.goal_tokens, ro.goal_mask, ro.reset[0])
    a, logp, v, new_carry, key = act(*args, jax.random.key(0), jnp.asarray(False))
    assert a.dtype == jnp.int32 and ((a >= 0) & (a < 7)).all() and (logp <= 0).all()
    g1 = act(*args, jax.random.key(1), jnp.asarray(True))[0]
    g2 = act(*args, jax.random.key(2), jnp.asarray(True))[0]
    np.testing.assert_array_equal(g1, g2)
    value = agent.make_value(tiny_network)(*args)
    np.testing.assert_allclose(value, v, rtol=1e-5)


def test_critic_warmup_update_moves_the_critic_head_alone():
    # The warm-up of a cloned policy's critic: value loss only, every other parameter untouched
    # (exactly, whatever the optimiser's moments), and the value loss goes down.
    template, _ = _setup("ppo")
    warmup = learners.make_ppo_update(PPO, critic_only=True)
    ro = random_rollout(6)
    state, first = warmup(copy_state(template), ro, jax.random.key(1))
    for i in range(5):
        state, last = warmup(state, ro, jax.random.key(2 + i))
    moved = jax.tree_util.tree_map_with_path(
        lambda path, new, old: (learners.in_critic_head(path), not np.array_equal(new, old)),
        state.params, template.params)
    flags = jax.tree.leaves(moved, is_leaf=lambda x: isinstance(x, tuple))
    assert any(head and changed for head, changed in flags)  # the head learnt
    assert not any(changed for head, changed in flags if not head)  # nothing else moved
    assert float(last["value_loss"]) < float(first["value_loss"])
