"""The advisor: a second network of the planner's architecture that learns to predict the
teacher's labels, so that the teacher can steer exploration without touching the Q-values.

The agreement bonus and the margin loss put the teacher into what the DQN learns: where its
labels are wrong, the Q-values learn the wrong thing, and what was learnt outlasts the teaching
(docs/results.md: the LLM-taught DQN stays below pure DQN at 1e6 frames even when the
teaching ends at 100k). The advisor is trained by cross-entropy on the labelled states of the
replay batches (the labels merged as for the bonus) and read only when the planner explores: an
exploratory choice is then drawn from the advisor's softmax over the valid choices instead of
uniformly. The greedy policy, and so every evaluation, is the Q-network's alone.

Its logged loss and accuracy are means over the batches of the log interval, each over its
labelled states (a batch without one counts 0).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax.training.train_state import TrainState

from jaxhrl.planner.dqn import Batch, masked
from jaxhrl.nets.planner import PlannerNet


def init_advisor(net: PlannerNet, grid_shape, key, lr: float) -> TrainState:
    def create(key):
        params = net.init(key, jnp.zeros((1, *grid_shape), jnp.uint8), jnp.ones((1, 4), jnp.int32),
                          jnp.ones((1, 4), bool))
        state = TrainState.create(apply_fn=net.apply, params=params, tx=optax.adam(lr))
        return state.replace(step=jnp.zeros((), jnp.int32))

    return jax.device_put(jax.jit(create)(key), jax.devices()[0])


def advice_loss(logits, valid, label, has_label):
    """(mean cross-entropy, accuracy) over the labelled states whose label is a valid choice,
    the softmax taken over the valid choices (0, 0 where there are none)."""
    lab = jnp.maximum(label, 0)
    usable = (has_label * jnp.take_along_axis(valid, lab[:, None], -1)[:, 0]).astype(logits.dtype)
    log_p = jax.nn.log_softmax(masked(logits, valid), -1)
    nll = -jnp.take_along_axis(log_p, lab[:, None], -1)[:, 0]
    right = (jnp.argmax(log_p, -1) == lab).astype(logits.dtype)
    count = jnp.maximum(usable.sum(), 1.0)
    return (usable * nll).sum() / count, (usable * right).sum() / count


def make_advice_update(net: PlannerNet):
    """Jitted ``update(advisor, batch, label, has_label) -> (advisor, metrics)``."""

    def update(state: TrainState, batch: Batch, label, has_label):
        def loss_fn(params):
            logits = net.apply(params, batch.grid, batch.tokens, batch.mask)
            loss, accuracy = advice_loss(logits, batch.valid, label, has_label)
            return loss, {"advice_loss": loss, "advice_accuracy": accuracy}

        grads, metrics = jax.grad(loss_fn, has_aux=True)(state.params)
        return state.apply_gradients(grads=grads), metrics

    return jax.jit(update, donate_argnums=0)
