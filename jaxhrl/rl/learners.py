"""Jitted recurrent PPO and A2C updates: pure ``make_*_update(cfg)`` factories.

Both replay the rollout as chunks of ``recurrence`` steps from the LSTM carry stored at each
chunk's start (truncated BPTT), and both minibatch over sequences, never over time.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax

from jaxhrl.rl.agent import Rollout, gae, make_sequences, policy_outputs, take_sequences


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    num_envs: int = 64
    """Parallel environments in the host loop."""
    num_steps: int = 40
    """Steps per env per rollout (2560 frames with 64 envs, as BabyAI/rl-starter-files)."""
    recurrence: int = 20
    """BPTT length: each rollout is cut into chunks of this many steps."""
    epochs: int = 4
    """Passes over each rollout."""
    minibatches: int = 2
    """Minibatches per epoch, split over the (env, chunk) sequences."""
    lr: float = 1e-3
    """Adam learning rate (rl-starter-files' value)."""
    adam_eps: float = 1e-8
    """Adam epsilon."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda: bias/variance trade-off of the advantage estimates."""
    clip_eps: float = 0.2
    """PPO ratio clip, also the value clip when value_clip is on."""
    value_clip: bool = True
    """Clip the value update around the old value (max of clipped and unclipped loss)."""
    value_coef: float = 0.5
    """Weight of the value loss."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""
    normalize_advantages: bool = False
    """Normalise advantages per minibatch (the original did not)."""
    critic_warmup: int = 0
    """Frames at the start of PPO (after any imitation frames) in which only the critic's head
    learns, on the value loss, the actor and the shared torso frozen: a policy cloned offline
    starts with an untrained critic, whose first gradients through the shared torso would move the
    policy before its advantages mean anything (0: none)."""

    def __post_init__(self):
        if min(self.num_envs, self.num_steps, self.recurrence, self.minibatches) <= 0:
            return  # a non-positive size: `runs.config.check_ranges` reports it, naming the option
        if self.num_steps % self.recurrence:
            raise ValueError("num_steps must be a multiple of recurrence")
        sequences = self.num_envs * self.num_steps // self.recurrence
        if sequences % self.minibatches:
            raise ValueError(f"{sequences} sequences do not split into {self.minibatches} minibatches")


@dataclasses.dataclass(frozen=True)
class A2CConfig:
    num_envs: int = 64
    """Parallel environments in the host loop."""
    num_steps: int = 5
    """Steps per env per update (the A2C paper's 5)."""
    recurrence: int = 5
    """BPTT length (a divisor of num_steps)."""
    lr: float = 1e-3
    """RMSprop learning rate."""
    rmsprop_decay: float = 0.99
    """RMSprop decay of the squared-gradient average (PyTorch's alpha)."""
    rmsprop_eps: float = 1e-8
    """RMSprop epsilon, added outside the square root as in PyTorch."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    value_coef: float = 0.5
    """Weight of the value loss."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip."""

    def __post_init__(self):
        if self.recurrence > 0 and self.num_steps % self.recurrence:  # <= 0: check_ranges reports it
            raise ValueError("num_steps must be a multiple of recurrence")


def make_ppo_optimizer(cfg: PPOConfig):
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr, eps=cfg.adam_eps))


def make_a2c_optimizer(cfg: A2CConfig):
    # eps outside the square root, as PyTorch's RMSprop (the original's optimiser).
    return optax.chain(
        optax.clip_by_global_norm(cfg.max_grad_norm),
        optax.rmsprop(cfg.lr, decay=cfg.rmsprop_decay, eps=cfg.rmsprop_eps, eps_in_sqrt=False),
    )


def ppo_loss(params, apply_fn, seqs, goal_tokens, goal_mask, cfg: PPOConfig):
    """Clipped-surrogate PPO loss (Schulman et al., 2017) with optional value clipping."""
    log_prob, entropy, value = policy_outputs(params, apply_fn, seqs, goal_tokens, goal_mask)
    adv = seqs.advantage
    if cfg.normalize_advantages:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    log_ratio = log_prob - seqs.log_prob
    ratio = jnp.exp(log_ratio)
    clipped = jnp.clip(ratio, 1.0 - cfg.clip_eps, 1.0 + cfg.clip_eps)
    policy_loss = -jnp.minimum(ratio * adv, clipped * adv).mean()
    value_err = (value - seqs.target) ** 2
    if cfg.value_clip:
        value_clipped = seqs.value + jnp.clip(value - seqs.value, -cfg.clip_eps, cfg.clip_eps)
        value_err = jnp.maximum(value_err, (value_clipped - seqs.target) ** 2)
    value_loss = 0.5 * value_err.mean()
    entropy = entropy.mean()
    loss = policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * entropy
    return loss, {
        "loss": loss,
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": entropy,
        "approx_kl": ((ratio - 1.0) - log_ratio).mean(),
        "clip_frac": (jnp.abs(ratio - 1.0) > cfg.clip_eps).mean(),
    }


CRITIC_HEAD = ("critic", "critic_out")  # the layers only the value passes through


def in_critic_head(path) -> bool:
    return any(getattr(k, "key", None) in CRITIC_HEAD for k in path)


def minibatch_sgd(loss_fn, epochs: int, minibatches: int, trainable=None):
    """``run(state, seqs, goal_tokens, goal_mask, key)``: epochs x minibatches of SGD over
    sequences. ``trainable(path) -> bool``, if given, picks the parameters that learn: the others'
    gradients are zeroed (so the norm clip sees only the rest) and their values kept exactly as
    they were (whatever moments the optimiser holds for them)."""

    def only_trainable(new, old):
        return jax.tree_util.tree_map_with_path(lambda path, a, b: a if trainable(path) else b, new, old)

    def run(state, seqs, goal_tokens, goal_mask, key):
        num_seqs = seqs.action.shape[1]

        def minibatch(state, idx):
            batch = take_sequences(seqs, idx)
            grads, metrics = jax.grad(loss_fn, has_aux=True)(state.params, state.apply_fn, batch,
                                                             goal_tokens, goal_mask)
            if trainable is not None:
                grads = only_trainable(grads, jax.tree.map(jnp.zeros_like, grads))
            metrics["grad_norm"] = optax.global_norm(grads)
            new = state.apply_gradients(grads=grads)
            if trainable is not None:
                new = new.replace(params=only_trainable(new.params, state.params))
            return new, metrics

        def epoch(state, key):
            perm = jax.random.permutation(key, num_seqs).reshape(minibatches, -1)
            return jax.lax.scan(minibatch, state, perm)  # a scan, not a Python loop: compiles once

        state, metrics = jax.lax.scan(epoch, state, jax.random.split(key, epochs))
        return state, jax.tree.map(jnp.mean, metrics)

    return run


def _value_loss_only(*args, cfg: PPOConfig):
    _, metrics = ppo_loss(*args, cfg)
    return metrics["value_loss"], metrics


def make_ppo_update(cfg: PPOConfig, critic_only: bool = False):
    """Jitted ``update(state, rollout, key) -> (state, metrics)``: epochs x minibatches of SGD.
    ``critic_only``: the critic warm-up's update, the value loss alone and only the critic's head
    moved (`in_critic_head`); the metrics are the same."""
    if critic_only:
        sgd = minibatch_sgd(lambda *args: _value_loss_only(*args, cfg=cfg), cfg.epochs, cfg.minibatches,
                             in_critic_head)
    else:
        sgd = minibatch_sgd(lambda *args: ppo_loss(*args, cfg), cfg.epochs, cfg.minibatches)

    def update(state, rollout: Rollout, key):
        adv = gae(rollout.reward, rollout.done, rollout.value, rollout.last_value, cfg.gamma, cfg.gae_lambda)
        seqs = make_sequences(rollout, adv, cfg.recurrence)
        return sgd(state, seqs, rollout.goal_tokens, rollout.goal_mask, key)

    return jax.jit(update, donate_argnums=0)


def a2c_loss(params, apply_fn, seqs, goal_tokens, goal_mask, cfg: A2CConfig):
    """Advantage actor-critic loss (Mnih et al., 2016) on GAE advantages."""
    log_prob, entropy, value = policy_outputs(params, apply_fn, seqs, goal_tokens, goal_mask)
    policy_loss = -(log_prob * seqs.advantage).mean()
    value_loss = 0.5 * ((value - seqs.target) ** 2).mean()
    entropy = entropy.mean()
    loss = policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * entropy
    return loss, {"loss": loss, "policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy}


def make_a2c_update(cfg: A2CConfig):
    """Jitted ``update(state, rollout, key) -> (state, metrics)``: one RMSprop step.

    ``key`` is unused; it keeps the signature of `make_ppo_update` so the loop is shared.
    """

    def update(state, rollout: Rollout, key):
        del key
        adv = gae(rollout.reward, rollout.done, rollout.value, rollout.last_value, cfg.gamma, cfg.gae_lambda)
        seqs = make_sequences(rollout, adv, cfg.recurrence)
        grads, metrics = jax.grad(a2c_loss, has_aux=True)(
            state.params, state.apply_fn, seqs, rollout.goal_tokens, rollout.goal_mask, cfg
        )
        metrics["grad_norm"] = optax.global_norm(grads)
        return state.apply_gradients(grads=grads), metrics

    return jax.jit(update, donate_argnums=0)
