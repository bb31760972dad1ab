"""A learned route planner for the whole-grid skill network: value iteration in min-plus form.

The whole-grid encoder (`grid_encoder.GridEncoder`) sees every cell, but it reads the grid
through pooled convolutions and an MLP, and on a 3x3-room grid its failures are routes: it heads
for a doorway whose far side a ball blocks, or for the room that is nearest as the crow flies,
and turns on the spot. Following a shortest route takes as many steps of reasoning as the route
has cells, which a fixed stack of small convolutions cannot do. A value-iteration network
(Tamar et al., 2016) builds those steps into the network: from the goal-conditioned cell features
it computes, per channel, a cost to enter each cell and a cost of ending at it (low at the
goal's cells), then relaxes a distance map over the four neighbours a fixed number of times,

    D <- min(end, enter + min over neighbours of D),

which with ``enter`` = 1 on free cells, a large cost on walls and ``end`` = 0 on the goal is the
shortest-route distance, the route expert's own map (`route.route_distances`). Here both maps are
learned (several channels: e.g. one for the key and one for the door an unlock needs), and the
network reads the distances around the agent, relative to its own cell, in its egocentric frame:
which neighbour lies on a shorter route.

Everything is elementwise or a shift, so it stays fast on XLA:CPU inside the update's loops.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

OUTSIDE = 1e4  # distance beyond the grid's edge (the canvas is walled anyway)


def _relax_step(dist, end, enter):
    """One min-plus relaxation of [B, W, H, C] distances."""
    padded = jnp.pad(dist, ((0, 0), (1, 1), (1, 1), (0, 0)), constant_values=OUTSIDE)
    nearest = jnp.minimum(jnp.minimum(padded[:, :-2, 1:-1], padded[:, 2:, 1:-1]),
                          jnp.minimum(padded[:, 1:-1, :-2], padded[:, 1:-1, 2:]))
    return jnp.minimum(end, enter + nearest)


def relax(end, enter, steps: int, grad_steps: int | None = None):
    """[B, W, H, C] costs -> [B, W, H, C] distances after ``steps`` min-plus relaxations over the
    four neighbours (a cell ``steps`` or more cells from every low ``end`` keeps its ``end``).

    ``grad_steps``: differentiate through the last that many relaxations only, the earlier ones
    held constant (a truncated, "Jacobian-free" gradient of an iterated map, as for fixed-point
    networks: costs then learn from the route's last cells before the reading window, and the
    whole backward pass costs that many steps instead of ``steps``; measured in docs/skills.md).
    None: through all of them."""

    def step(_, dist, end=end, enter=enter):
        return _relax_step(dist, end, enter)

    held = 0 if grad_steps is None else max(steps - grad_steps, 0)
    dist = end
    if held:
        frozen_end, frozen_enter = jax.lax.stop_gradient(end), jax.lax.stop_gradient(enter)
        dist = jax.lax.fori_loop(0, held, lambda i, d: step(i, d, frozen_end, frozen_enter), frozen_end)
    return jax.lax.fori_loop(0, steps - held, step, dist)


SETTLE_CHECK = 8  # relaxations between two checks for a settled map (a divisor of the steps)


def settle(end, enter, steps: int):
    """Costs laid out [W, H, B, C] (as the acting network looks them up, so that no transposed
    copy is made) -> distances [B, W, H, C]: `relax`'s forward value, bit for bit, in fewer
    steps (no gradient; for acting).

    A relaxation that leaves every distance unchanged has reached the map's fixed point, and
    every later one would leave it unchanged too, so stopping there gives exactly the distances
    of all ``steps`` (each step's additions and minima are the same floating-point operations).
    On the shipped skills' levels the maps settle after 30-47 steps of the 64. The check runs
    after every `SETTLE_CHECK` steps (a loop iteration costs about as much as a few steps on
    XLA:CPU). The distances are laid out [W, H, B * C] inside the loop: the neighbours' shifts
    then move whole rows and the minima run over long contiguous vectors."""
    w, h, b, c = end.shape
    end_r, enter_r = end.reshape(w, h, b * c), enter.reshape(w, h, b * c)
    chunk = SETTLE_CHECK if steps % SETTLE_CHECK == 0 else 1

    def step(dist):
        padded = jnp.pad(dist, ((1, 1), (1, 1), (0, 0)), constant_values=OUTSIDE)
        nearest = jnp.minimum(jnp.minimum(padded[:-2, 1:-1], padded[2:, 1:-1]),
                              jnp.minimum(padded[1:-1, :-2], padded[1:-1, 2:]))
        return jnp.minimum(end_r, enter_r + nearest)

    def body(state):
        k, dist, _ = state
        for _ in range(chunk - 1):
            dist = step(dist)
        new = step(dist)
        return k + chunk, new, jnp.any(new != dist)

    _, dist, _ = jax.lax.while_loop(lambda state: (state[0] < steps) & state[2], body, (0, end_r, True))
    return jnp.transpose(dist.reshape(w, h, b, c), (2, 0, 1, 3))


def egocentric_readout(dist, agent_xy, offsets, acting: bool = False):
    """Distances [B, W, H, C] read at the egocentric window cells ``agent_xy`` [B, 2] +
    ``offsets`` [B, S, S, 2] (heading-rotated, `grid_encoder.window_offsets`), minus the distance
    at the agent's own cell: [B, S, S, C], 0 beyond the grid. A one-hot matrix product rather
    than a gather, so that its gradient is a product too (a gather's is slow on XLA:CPU).
    ``acting``: a gather after all (no gradient is needed; the product's one non-zero term is
    the gathered value itself, so the two agree exactly), at a third of the cost."""
    b, w, h, c = dist.shape
    xs = agent_xy[:, 0, None, None] + offsets[..., 0]
    ys = agent_xy[:, 1, None, None] + offsets[..., 1]
    inside = (xs >= 0) & (xs < w) & (ys >= 0) & (ys < h)
    cells = jnp.where(inside, xs * h + ys, -1).reshape(b, -1)  # -1: a zero row of the one-hot
    flat = dist.reshape(b, w * h, c)
    own = flat[jnp.arange(b), agent_xy[:, 0] * h + agent_xy[:, 1]]  # [B, C]
    if acting:
        picked = jnp.take_along_axis(flat, jnp.maximum(cells, 0)[..., None], axis=1)
        picked = jnp.where(inside.reshape(b, -1, 1), picked, 0.0)
    else:
        pick = jax.nn.one_hot(cells, w * h, dtype=dist.dtype)  # [B, S*S, W*H]
        picked = jnp.einsum("bkn,bnc->bkc", pick, flat)
    window = picked - own[:, None] * inside.reshape(b, -1, 1)
    return window.reshape(*offsets.shape[:3], c)


class RoutePlanner(nn.Module):
    """Goal-conditioned cell features [B, W, H, F] -> route features [B, S * S * channels]."""

    channels: int
    steps: int
    grad_steps: int | None = None
    acting: bool = False  # no gradient needed: stop the relaxation once the map has settled

    @nn.compact
    def __call__(self, cells, agent_xy, offsets, costs=None, dist=None):
        """``costs``: (ending, entering) costs already made, laid out [W, H, B, C] (acting, from
        `grid_encoder.cell_tables`); None: computed here from ``cells``. ``dist`` [B, W, H, C]:
        the distances themselves, already settled from those costs (acting: `settle` over
        the envs of every skill at once, `skills.frozen`)."""
        if dist is None and costs is None:
            # softplus keeps both costs positive; the +0.1 keeps every step of a route costing
            # something, so a distance map cannot go flat. At the start, ending costs about 3 and
            # varies by about 0.4 from cell to cell, and a step costs about 0.12: were the ending
            # costs nearly the same everywhere, no route would be shorter than ending at once, and
            # the entering costs would get no gradient at all.
            spread = nn.initializers.variance_scaling(16.0, "fan_in", "truncated_normal")
            end = jax.nn.softplus(nn.Dense(self.channels, kernel_init=spread,
                                           bias_init=nn.initializers.constant(3.0), name="end")(cells))
            enter = jax.nn.softplus(nn.Dense(self.channels, bias_init=nn.initializers.constant(-4.0),
                                             name="enter")(cells)) + 0.1
            dist = relax(end, enter, self.steps, self.grad_steps)
        elif dist is None:
            dist = settle(*costs, self.steps)
        window = egocentric_readout(dist, agent_xy, offsets, self.acting)
        # tanh: what matters is which neighbour is nearer, not by how much a wall is.
        return jnp.tanh(window).reshape(agent_xy.shape[0], -1)
