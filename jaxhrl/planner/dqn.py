"""Double DQN over options, as pure jitted functions (the replay buffer lives on the host).

Transitions are option-level (SMDP): the target is ``r + bonus + d * Q_target(s', a*)`` with
``r = sum_t gamma^t r_t`` over the option, ``d = gamma^k`` (0 where the episode terminated) and
``a* = argmax_a Q_online(s', a)`` over the choices valid in s' (double Q-learning). The teacher's
bonus is ``lam * mean(skill, colour, type match)`` between the label and the transition's taken
choice (or, with ``literal``, the paper's variant: the online network's current greedy choice).

With ``margin_weight`` > 0 the labels also enter the loss directly, as in DQfD (Hester et al.,
2018): on a labelled transition, the large-margin loss ``max_a [Q(s, a) + m (a != label)] -
Q(s, label)`` over the valid choices asks the labelled choice to beat every other by ``m``. The
bonus only reaches a choice the planner happened to take; the margin loss also tells it which
choice it should have taken.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax.training.train_state import TrainState

from jaxhrl.env import grammar
from jaxhrl.nets.planner import PlannerNet

NEG = -1e9  # Q of a masked choice


@dataclasses.dataclass(frozen=True)
class DQNConfig:
    lr: float = 3e-4
    """Adam learning rate."""
    batch_size: int = 32
    buffer_size: int = 50_000
    """Replay capacity in options (1e6 frames are about 30-50k options)."""
    warmup: int = 500
    """Options in the buffer before the first gradient step."""
    updates_per_option: float = 1.0
    """Gradient steps per finished option after warm-up (fractions accumulate: 0.5 = one per two)."""
    n_step: int = 1
    """Options combined into one transition (n-step returns over options)."""
    double_q: bool = True
    target_tau: float = 0.005
    """Polyak factor of the target network per gradient step."""
    huber_delta: float = 1.0
    max_grad_norm: float = 10.0
    clip_each_network: bool = True
    """With a prior beside the Q-values (`prior.PriorQNet`: --advice prior, prior-select,
    tiebreak, tiebreak-select), clip the Q-network's and the prior's gradients each by its own
    norm: under one norm over both, the prior's cross-entropy (its gradient 100-200x the TD
    loss's) scales the Q-values' steps down by how many labels a batch holds, so what they learn
    would depend on the teacher. False: one norm over both (runs saved before this option)."""
    eps_start: float = 1.0
    eps_end: float = 0.05
    eps_fraction: float = 0.25
    """Fraction of the frame budget over which epsilon decays linearly. Above 1 the run ends
    before epsilon reaches eps_end: 2.5 with 100k frames explores as the first 100k frames of a
    1e6-frame run at the default 0.25."""
    margin_weight: float = 1.0
    """Weight of the large-margin loss on labelled transitions (0: the teacher acts only
    through the bonus, the paper's method)."""
    margin: float = 0.1
    """m: how far the labelled choice's Q-value must exceed every other valid choice's."""


class DQNState(TrainState):
    target_params: dict = None


class Batch(NamedTuple):
    grid: jax.Array  # [B, W, H, 6] uint8
    tokens: jax.Array  # [B, L] int32
    mask: jax.Array  # [B, L] bool
    valid: jax.Array  # [B, 48] bool
    action: jax.Array  # [B] int32
    reward: jax.Array  # [B] float32
    discount: jax.Array  # [B] float32: gamma^k, 0 where terminated
    next_grid: jax.Array  # [B, W, H, 6]
    next_valid: jax.Array  # [B, 48]


def match_matrix() -> np.ndarray:
    """[48, 48] float32: mean of (skill, colour, type) equalities between two choices."""
    c = grammar.CHOICES
    return np.array([[(a.skill == b.skill) + (a.color == b.color) + (a.type == b.type) for b in c]
                     for a in c], np.float32) / 3.0


def clip_each_network(max_norm: float) -> optax.GradientTransformation:
    """`optax.clip_by_global_norm` on the Q-network and on the prior separately where the
    parameters hold both (top-level "q" and "prior"), else on the whole tree as usual. Stateless,
    like the clip it replaces, so checkpoints keep their shape."""
    clip = optax.clip_by_global_norm(max_norm)

    def update(updates, params=None):
        top = updates["params"]
        if set(top) != {"q", "prior"}:
            return clip.update(updates, clip.init(updates))[0]
        return {**updates, "params": {k: clip.update(v, clip.init(v))[0] for k, v in top.items()}}

    return optax.stateless(update)


def init_dqn_state(net: PlannerNet, cfg: DQNConfig, grid_shape, key) -> DQNState:
    clip = clip_each_network if cfg.clip_each_network else optax.clip_by_global_norm
    tx = optax.chain(clip(cfg.max_grad_norm), optax.adam(cfg.lr))

    def create(key):
        params = net.init(key, jnp.zeros((1, *grid_shape), jnp.uint8), jnp.ones((1, 4), jnp.int32),
                          jnp.ones((1, 4), bool))
        state = DQNState.create(apply_fn=net.apply, params=params, tx=tx,
                                target_params=jax.tree.map(jnp.copy, params))  # own buffers: both donated
        return state.replace(step=jnp.zeros((), jnp.int32))

    return jax.device_put(jax.jit(create)(key), jax.devices()[0])  # jitted: see agent.init_train_state


def masked(q, valid):
    return jnp.where(valid, q, NEG)


def make_q_values(net: PlannerNet):
    """Jitted ``q(params, grid, tokens, mask, valid) -> [B, 48]`` with invalid choices at NEG."""
    return jax.jit(lambda params, grid, tokens, mask, valid: masked(net.apply(params, grid, tokens, mask), valid))


def margin_loss(q, valid, label, has_label, margin: float):
    """Mean over the labelled transitions whose label is a valid choice of
    ``max_a [Q(s, a) + margin (a != label)] - Q(s, label)`` (0 where there are none)."""
    lab = jnp.maximum(label, 0)
    usable = has_label * jnp.take_along_axis(valid, lab[:, None], -1)[:, 0]
    q_label = jnp.take_along_axis(q, lab[:, None], -1)[:, 0]
    others = masked(q, valid) + margin * (1.0 - jax.nn.one_hot(lab, q.shape[-1]))
    return (usable * (others.max(-1) - q_label)).sum() / jnp.maximum(usable.sum(), 1.0)


def make_dqn_update(net: PlannerNet, cfg: DQNConfig, extra_loss=None):
    """Jitted ``update(state, batch, label, has_label, lam, literal, margin_scale=1) -> (state, metrics)``;
    ``margin_scale`` multiplies ``margin_weight`` (a traced scalar, so annealing it does not recompile).
    ``extra_loss(params, batch, label, has_label, q) -> (loss, metrics)``: a term added to the loss
    (``q``: the batch's Q-values, already computed, so the term need not run the network again)
    (the Q-prior's, `prior`)."""
    return jax.jit(dqn_update(net, cfg, extra_loss), donate_argnums=0)


def dqn_update(net: PlannerNet, cfg: DQNConfig, extra_loss=None):
    """`make_dqn_update`'s function before jitting (for updates that combine several)."""
    matches = jnp.asarray(match_matrix())

    def update(state: DQNState, batch: Batch, label, has_label, lam, literal, margin_scale=1.0):
        q_next_target = net.apply(state.target_params, batch.next_grid, batch.tokens, batch.mask)
        if cfg.double_q:
            q_next_online = net.apply(state.params, batch.next_grid, batch.tokens, batch.mask)
            best = jnp.argmax(masked(q_next_online, batch.next_valid), -1)
            bootstrap = jnp.take_along_axis(q_next_target, best[:, None], -1)[:, 0]
        else:
            bootstrap = masked(q_next_target, batch.next_valid).max(-1)

        def loss_fn(params):
            q = net.apply(params, batch.grid, batch.tokens, batch.mask)
            greedy = jnp.argmax(masked(jax.lax.stop_gradient(q), batch.valid), -1)
            compared = jnp.where(literal, greedy, batch.action)
            bonus = lam * has_label * matches[compared, jnp.maximum(label, 0)]
            target = batch.reward + bonus + batch.discount * bootstrap
            q_taken = jnp.take_along_axis(q, batch.action[:, None], -1)[:, 0]
            loss = optax.huber_loss(q_taken, jax.lax.stop_gradient(target), delta=cfg.huber_delta).mean()
            metrics = {"loss": loss, "q_taken": q_taken.mean(), "bonus": bonus.mean(), "target": target.mean()}
            if cfg.margin_weight > 0:
                margin = margin_loss(q, batch.valid, label, has_label, cfg.margin)
                loss = loss + cfg.margin_weight * margin_scale * margin
                metrics.update(loss=loss, margin_loss=margin)
            if extra_loss is not None:
                extra, extra_metrics = extra_loss(params, batch, label, has_label, jax.lax.stop_gradient(q))
                loss = loss + extra
                metrics.update(extra_metrics, loss=loss)
            return loss, metrics

        grads, metrics = jax.grad(loss_fn, has_aux=True)(state.params)
        state = state.apply_gradients(grads=grads)
        target = optax.incremental_update(state.params, state.target_params, cfg.target_tau)
        metrics["grad_norm"] = optax.global_norm(grads)
        return state.replace(target_params=target), metrics

    return update


def epsilon(cfg: DQNConfig, frames: int, total_frames: int) -> float:
    progress = min(1.0, frames / max(1.0, cfg.eps_fraction * total_frames))
    return cfg.eps_start + progress * (cfg.eps_end - cfg.eps_start)
