"""The skill network, an actor-critic of pure Flax (Linen) modules: an encoder of what the skill
sees (`encoders`, `grid_encoder`), an optional LSTM memory, and actor and critic heads that
read the goal's encoding.

* The goal GRU runs once per *distinct* mission (a table gathered by a per-frame index), not per
  frame: the goal is constant within an episode, and the per-frame GRU dominated a prototype's
  update. Acting runs it on the step's missions, trimmed to a bucketed length.
"""

from __future__ import annotations

from typing import Callable

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxhrl.env import vocab
from jaxhrl.nets.encoders import BowFilmEncoder, ImageEncoder
from jaxhrl.nets.grid_encoder import GridEncoder
from jaxhrl.nets.layers import NUM_ACTIONS, NetworkConfig


class GoalEncoder(nn.Module):
    """Masked GRU over mission tokens [U, L] (+ mask) -> final hidden state [U, goal]."""

    cfg: NetworkConfig

    @nn.compact
    def __call__(self, tokens, mask):
        words = nn.Embed(vocab.VOCAB_SIZE, self.cfg.word_embed)(tokens)  # [U, L, E]
        cell = nn.GRUCell(self.cfg.goal)
        # Padding leaves the state unchanged, so the result does not depend on padded length.
        scan = nn.scan(
            _masked_step, variable_broadcast="params", split_rngs={"params": False},
            in_axes=1, out_axes=1,
        )
        h0 = jnp.zeros((tokens.shape[0], self.cfg.goal))
        h, _ = scan(cell, h0, (words, mask))
        return h


def _masked_step(cell, h, xs):
    x, m = xs
    new_h, _ = cell(h, x)
    return jnp.where(m[:, None], new_h, h), None


class _Gate(nn.Module):
    """One gate's kernel (and bias) under the names flax's `OptimizedLSTMCell` uses, so checkpoints
    written with that cell load unchanged."""

    features: int
    use_bias: bool
    kernel_init: Callable

    @nn.compact
    def __call__(self, in_features: int):
        kernel = self.param("kernel", self.kernel_init, (in_features, self.features))
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,)) if self.use_bias else None
        return kernel, bias


class _LSTMWeights(nn.Module):
    """Concatenated (i, f, g, o) input and recurrent weights of an LSTM, `OptimizedLSTMCell`'s init."""

    features: int

    @nn.compact
    def __call__(self, in_features: int):
        gates = "ifgo"
        w_in = [_Gate(self.features, False, nn.initializers.lecun_normal(), name=f"i{g}")(in_features)[0]
                for g in gates]
        hidden = [_Gate(self.features, True, nn.initializers.orthogonal(), name=f"h{g}")(self.features)
                  for g in gates]
        return (jnp.concatenate(w_in, -1), jnp.concatenate([k for k, _ in hidden], -1),
                jnp.concatenate([b for _, b in hidden], -1))


class ResetLSTM(nn.Module):
    """LSTM over time [T, B, D] whose carry is zeroed where ``reset`` [T, B] starts an episode.

    The input projection of all T x B frames is one matmul before the time scan; only the
    recurrent [B, M] x [M, 4M] product runs per step. Inside the scan the input projection was
    64-row matmuls, the PPO update's largest cost (same numbers as `nn.OptimizedLSTMCell`,
    whose parameter names and init this keeps).
    """

    features: int

    @nn.compact
    def __call__(self, carry, xs):
        x, reset = xs
        w_in, w_hidden, bias = _LSTMWeights(self.features, name="OptimizedLSTMCell_0")(x.shape[-1])
        x_proj = jnp.dot(x, w_in) + bias  # [T, B, 4M], outside the loop

        def step(carry, inputs):
            gates_x, reset_t = inputs
            c, h = jax.tree.map(lambda v: jnp.where(reset_t[:, None], 0.0, v), carry)
            i, f, g, o = jnp.split(gates_x + jnp.dot(h, w_hidden), 4, axis=-1)
            c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(g)
            h = jax.nn.sigmoid(o) * jnp.tanh(c)
            return (c, h), h

        return jax.lax.scan(step, carry, (x_proj, reset))

    @staticmethod
    def initial_carry(batch: int, features: int):
        zeros = jnp.zeros((batch, features))
        return zeros, zeros


class ActorCritic(nn.Module):
    """The skill network. `__call__` unrolls [T, B] frames from ``carry``.

    Inputs: image [T, B, V, V, 3] uint8, goal table tokens/mask [U, L], goal_index [T, B] into
    that table, reset [T, B] bool. Returns (carry, logits [T, B, 7], value [T, B]).
    """

    cfg: NetworkConfig = NetworkConfig()
    acting: bool = False
    """Forward passes only (the frozen skills): the same outputs, computed without what only a
    gradient needs (`route_planner.settle`)."""

    @nn.compact
    def __call__(self, carry, image, goal_tokens, goal_mask, goal_index, reset, goal=None, tables=None,
                 plan_dist=None):
        """``goal`` [T, B, G]: the goals' encodings, already computed (`encode_goals`), instead
        of running the goal encoder over the table (the same numbers: it is what runs here).
        ``tables``: the grid encoder's `cell_tables` for the goal table (acting, arch grid);
        ``plan_dist`` [T * B, W, H, C]: its route planner's settled distances (acting, arch grid)."""
        t, b = image.shape[:2]
        if goal is None:
            goal = GoalEncoder(self.cfg)(goal_tokens, goal_mask)[goal_index]  # [T, B, G]
        frames = image.reshape(t * b, *image.shape[2:])
        plan = None
        if self.cfg.arch == "bow_film":
            features = BowFilmEncoder(self.cfg)(frames, goal.reshape(t * b, -1))
        elif self.cfg.arch == "grid":
            features, plan = GridEncoder(self.cfg, self.acting)(frames, goal.reshape(t * b, -1),
                                                                goal_index.reshape(-1), tables, plan_dist)
        else:
            features = ImageEncoder(self.cfg)(frames, goal.reshape(t * b, -1) if self.cfg.film else None)
        features = features.reshape(t, b, -1)  # conv over all frames at once, outside the scan
        plan = None if plan is None else plan.reshape(t, b, -1)
        if self.cfg.memory:
            if plan is not None:
                features = jnp.concatenate([features, plan], -1)
            carry, memory = ResetLSTM(self.cfg.memory)(carry, (features, reset))  # [T, B, M]
        else:  # no memory: the (empty) carry passes through
            torso = nn.Dense(self.cfg.head * 2, name="torso")(features)
            if plan is not None:
                # Zero at first: a network warm-started from one without the planner (whose
                # parameters it takes, `training.warm_start`) starts out acting exactly as it did.
                torso += nn.Dense(self.cfg.head * 2, use_bias=False, kernel_init=nn.initializers.zeros,
                                  name="torso_plan")(plan)
            memory = nn.relu(torso)
        x = jnp.concatenate([memory, goal], axis=-1)
        logits = nn.Dense(NUM_ACTIONS, name="actor_out")(nn.tanh(nn.Dense(self.cfg.head, name="actor")(x)))
        value = nn.Dense(1, name="critic_out")(nn.tanh(nn.Dense(self.cfg.head, name="critic")(x)))
        return carry, logits, value[..., 0]


def encode_goals(cfg: NetworkConfig, params, goal_tokens, goal_mask):
    """The goal encoder of an `ActorCritic`'s ``params`` over a goal table [U, L]: [U, G]."""
    return GoalEncoder(cfg).apply({"params": params["params"]["GoalEncoder_0"]}, goal_tokens, goal_mask)
