"""Pure JAX pieces shared by the PPO and A2C learners: state, acting, rollouts as sequences."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax.training.train_state import TrainState

from jaxhrl.nets.actor_critic import ActorCritic, ResetLSTM


class Rollout(NamedTuple):
    """One rollout of T steps from N envs, as the learners consume it (time-major)."""

    image: jax.Array  # [T, N, V, V, 3] uint8, o_t
    goal_index: jax.Array  # [T, N] int32, row of goal_tokens holding o_t's mission
    reset: jax.Array  # [T, N] bool, o_t starts an episode (the LSTM carry is zeroed)
    action: jax.Array  # [T, N] int32, a_t
    log_prob: jax.Array  # [T, N] float32, log pi_old(a_t | o_t)
    value: jax.Array  # [T, N] float32, V_old(o_t)
    reward: jax.Array  # [T, N] float32, r_t (+ gamma * V(o_final) where the episode was truncated)
    done: jax.Array  # [T, N] float32, 1 where the episode ended at t (no bootstrap across it)
    carry: tuple  # ([C, N, M], [C, N, M]) LSTM carry entering steps 0, R, 2R, ... (C = T / R)
    goal_tokens: jax.Array  # [U, L] int32, the rollout's distinct missions
    goal_mask: jax.Array  # [U, L] bool
    last_value: jax.Array  # [N] float32, V_old(o_T) for bootstrapping the last step
    expert_action: jax.Array | None = None  # [T, N] int32, an expert's action for o_t (-1: none); imitation only


def init_train_state(network: ActorCritic, tx, view_size: int | tuple[int, int], key) -> TrainState:
    """Fresh parameters and optimiser state; ``step`` is an int32 array (no retrace later).

    ``view_size``: the image's side, or its (width, height) (a full grid need not be square)."""
    width, height = (view_size, view_size) if isinstance(view_size, int) else view_size

    def create(key):
        carry = ResetLSTM.initial_carry(1, network.cfg.memory)
        params = network.init(
            key, carry, jnp.zeros((1, 1, width, height, 3), jnp.uint8),
            jnp.ones((1, 2), jnp.int32), jnp.ones((1, 2), bool), jnp.zeros((1, 1), jnp.int32),
            jnp.ones((1, 1), bool),
        )
        state = TrainState.create(apply_fn=network.apply, params=params, tx=tx)
        return state.replace(step=jnp.zeros((), jnp.int32))

    # One jitted call: eagerly, every op of the scans and of tx.init compiles on its own (15 s
    # on a busy core). Committed to the device like restored checkpoints are, so fresh and
    # restored states hit the same jit cache entry.
    return jax.device_put(jax.jit(create)(key), jax.devices()[0])


def _one_step(network, params, carry, image, tokens, mask, reset):
    """Network on one step of N envs; each env's mission is its own row of the goal table."""
    n = image.shape[0]
    goal_index = jnp.arange(n, dtype=jnp.int32)[None]
    carry, logits, value = network.apply(
        params, carry, image[None], tokens, mask, goal_index, reset[None]
    )
    return carry, logits[0], value[0]


def make_act(network: ActorCritic):
    """Jitted ``act(params, carry, image, tokens, mask, reset, key, greedy)``.

    Returns (action [N] int32, log_prob [N], value [N], carry, next key): one call per host step,
    and the key is split inside, since every eager JAX op in the host loop costs about as much
    as the whole call.
    """

    def act(params, carry, image, tokens, mask, reset, key, greedy):
        carry, logits, value = _one_step(network, params, carry, image, tokens, mask, reset)
        key, sample_key = jax.random.split(key)
        sampled = jax.random.categorical(sample_key, logits)
        action = jnp.where(greedy, jnp.argmax(logits, -1), sampled).astype(jnp.int32)
        log_prob = jnp.take_along_axis(jax.nn.log_softmax(logits), action[:, None], -1)[:, 0]
        return action, log_prob, value, carry, key

    return jax.jit(act)


def make_value(network: ActorCritic):
    """Jitted ``value(params, carry, image, tokens, mask, reset) -> V [N]`` for bootstrapping."""

    def value(params, carry, image, tokens, mask, reset):
        return _one_step(network, params, carry, image, tokens, mask, reset)[2]

    return jax.jit(value)


def gae(reward, done, value, last_value, gamma: float, lambda_: float):
    """Generalised advantage estimates [T, N] from rewards/dones/values [T, N], bootstrap [N].

    A_t = delta_t + gamma * lambda * (1 - done_t) * A_{t+1},
    delta_t = r_t + gamma * (1 - done_t) * V_{t+1} - V_t   (Schulman et al., 2016).
    """
    next_value = jnp.concatenate([value[1:], last_value[None]], axis=0)
    not_done = 1.0 - done
    delta = reward + gamma * not_done * next_value - value

    def backward(adv_next, xs):
        delta_t, not_done_t = xs
        adv = delta_t + gamma * lambda_ * not_done_t * adv_next
        return adv, adv

    _, adv = jax.lax.scan(backward, jnp.zeros_like(last_value), (delta, not_done), reverse=True)
    return adv


def to_sequences(x, recurrence: int):
    """[T, N, ...] -> [R, C * N, ...]: chunk c of env n becomes sequence c * N + n."""
    t, n = x.shape[:2]
    x = x.reshape(t // recurrence, recurrence, n, *x.shape[2:])
    x = jnp.swapaxes(x, 0, 1)
    return x.reshape(recurrence, (t // recurrence) * n, *x.shape[3:])


class Sequences(NamedTuple):
    """Rollout chunks of R steps, each replayed from the LSTM carry recorded at its start."""

    carry: tuple  # ([S, M], [S, M])
    image: jax.Array  # [R, S, V, V, 3]
    goal_index: jax.Array  # [R, S]
    reset: jax.Array  # [R, S]
    action: jax.Array  # [R, S]
    log_prob: jax.Array  # [R, S]
    value: jax.Array  # [R, S]
    advantage: jax.Array  # [R, S]
    target: jax.Array  # [R, S] return targets for the critic
    expert_action: jax.Array | None = None  # [R, S] (imitation only)


def make_sequences(rollout: Rollout, advantage, recurrence: int) -> Sequences:
    seq = lambda x: to_sequences(x, recurrence)  # noqa: E731
    carry = jax.tree.map(lambda c: c.reshape(c.shape[0] * c.shape[1], c.shape[-1]), rollout.carry)  # [C*N, M]
    return Sequences(
        carry, seq(rollout.image), seq(rollout.goal_index), seq(rollout.reset),
        seq(rollout.action), seq(rollout.log_prob), seq(rollout.value), seq(advantage),
        seq(advantage + rollout.value),
        None if rollout.expert_action is None else seq(rollout.expert_action),
    )


def take_sequences(seqs: Sequences, idx) -> Sequences:
    """Select sequences ``idx`` [B] (axis 0 of the carry, axis 1 of everything else)."""
    return Sequences(
        jax.tree.map(lambda c: c[idx], seqs.carry),
        *(None if x is None else jnp.take(x, idx, axis=1) for x in seqs[1:]),
    )


def policy_outputs(params, apply_fn, seqs: Sequences, goal_tokens, goal_mask):
    """Re-run the network over sequences: (log_prob [R, B], entropy [R, B], value [R, B])."""
    _, logits, value = apply_fn(
        params, seqs.carry, seqs.image, goal_tokens, goal_mask, seqs.goal_index, seqs.reset
    )
    log_probs = jax.nn.log_softmax(logits)
    log_prob = jnp.take_along_axis(log_probs, seqs.action[..., None], -1)[..., 0]
    entropy = -(jnp.exp(log_probs) * log_probs).sum(-1)
    return log_prob, entropy, value
