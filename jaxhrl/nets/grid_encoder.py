"""The whole-grid skill encoder (`NetworkConfig.arch` "grid") and what it reads of a grid: the
agent's cell, the egocentric window around it, and for acting the tables of its per-cell outputs."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxhrl.env import route
from jaxhrl.nets.layers import NUM_COLOR_IDS, NUM_OBJECT_IDS, Conv2x2, NetworkConfig, max_pool2
from jaxhrl.nets.route_planner import RoutePlanner


class GridEncoder(nn.Module):
    """Whole grid ids [B, W, H, 3] (`envs.grid_image`) and goal [B, G] -> features [B, F].

    Each cell's bag-of-words embedding is FiLM-modulated by the goal and passed through a per-cell
    layer before any pooling, so "this cell holds the goal's object" is computed at full
    resolution (BabyAI 1.1's grounding; the planner's network does the same). Two readings of
    those cell features follow:

    * the whole grid, allocentric and coarse: three 2x2 convs with two 2x2 max-pools, flattened
      (on a 3x3-room grid the last map is about one cell a room: which way to the goal's room);
    * an egocentric window of side 2 * ``window`` + 1 around the agent, rotated to its heading and
      flattened (where the next doorway or the goal lies relative to the agent, which the pooled
      map blurs; the egocentric frame makes that the same for every heading and position).

    The window is gathered from the ids (no gradient through the gather, which is slow to
    differentiate on XLA:CPU) and embedded by the same layers as the grid.

    Returns (features, plan): plan is the learned route planner's reading of the same cell
    features (`route_planner.RoutePlanner`) with ``plan_steps``, else None.
    """

    cfg: NetworkConfig
    acting: bool = False  # forward only (`route_planner.settle`)

    @nn.compact
    def __call__(self, image, goal, goal_index=None, tables=None, plan_dist=None):
        """``tables`` (acting only, with each frame's ``goal_index`` [B]): `cell_tables` of these
        parameters, which replace the per-cell layers by a lookup; ``plan_dist`` (acting only):
        the route planner's settled distances [B, W, H, C] of these frames, made beforehand
        (`route_costs`, then `route_planner.settle`)."""
        image = image.astype(jnp.int32)
        x, y, direction = agent_cell(image)
        window = egocentric_window(image, x, y, direction, self.cfg.window)
        if tables is None:
            c = self.cfg.channels
            scale, shift = jnp.split(nn.Dense(2 * c, name="film")(goal), 2, axis=-1)
            bow, cell = nn.Dense(c, name="bow"), nn.Dense(c, name="cell")

            def embed(ids):  # [B, ..., 3] ids -> [B, ..., c], conditioned on the goal
                return _embed_cells(bow, cell, ids, scale, shift, self.cfg.state_ids)

            cells, window_cells = embed(image), embed(window)
        else:
            rows = goal_index.reshape(-1)
            cells = tables[0][rows[:, None, None], cell_ids(image, self.cfg.state_ids)]
            window_cells = tables[0][rows[:, None, None], cell_ids(window, self.cfg.state_ids)]
        pooled = cells
        for i, features in enumerate(self.cfg.conv):
            pooled = nn.relu(Conv2x2(features)(pooled))
            if i < 2:
                pooled = max_pool2(pooled)
        b = image.shape[0]
        features = jnp.concatenate([pooled.reshape(b, -1), window_cells.reshape(b, -1),
                                    jax.nn.one_hot(direction, 4)], -1)
        if not self.cfg.plan_steps:
            return features, None
        offsets = jnp.asarray(window_offsets(self.cfg.plan_radius))[direction]
        planner = RoutePlanner(self.cfg.plan_channels, self.cfg.plan_steps, self.cfg.plan_grad_steps, self.acting)
        costs = None
        if tables is not None and plan_dist is None:
            costs = route_costs(tables[1], tables[2], image, rows, self.cfg.state_ids)
        return features, planner(cells, jnp.stack([x, y], -1), offsets, costs, plan_dist)


def route_costs(end, enter, image, goal_index, state_ids: int):
    """The route planner's (ending, entering) costs of grids ``image`` [B, W, H, 3] for goals
    ``goal_index`` [B], looked up in `cell_tables`' ``end`` and ``enter`` [U, N, C] (or, with a
    leading skill axis [K, U, N, C], ``goal_index`` a pair ([B] skill, [B] goal)), straight into
    the relaxation's [W, H, B, C] layout."""
    ids = jnp.transpose(cell_ids(image.astype(jnp.int32), state_ids), (1, 2, 0))
    index = tuple(i[None, None] for i in (goal_index if isinstance(goal_index, tuple) else (goal_index,)))
    return end[(*index, ids)], enter[(*index, ids)]


def _embed_cells(bow, cell, ids, scale, shift, state_ids: int):
    """The grid encoder's per-cell layers: ids [B, S, S, 3] and the goal's FiLM ``scale`` and
    ``shift`` [B, c] -> [B, S, S, c]: each cell's bag-of-words embedding (one Dense over its
    concatenated one-hot ids), modulated by the goal, then a per-cell layer."""
    sizes = (NUM_OBJECT_IDS, NUM_COLOR_IDS, state_ids)
    onehot = jnp.concatenate([jax.nn.one_hot(ids[..., i], n) for i, n in enumerate(sizes)], axis=-1)
    x = nn.relu(bow(onehot) * (1.0 + scale[:, None, None]) + shift[:, None, None])
    return nn.relu(cell(x))


def cell_tables(cfg: NetworkConfig, params, goals):
    """For acting: the grid encoder's per-cell outputs for every goal of ``goals`` [U, G] (the
    encodings of the goal table) and every (object, colour, state) triple a cell can hold, as
    tables [U, N, c] of cell features, and [U, N, C] of the route planner's ending and entering
    costs (None without a planner). A cell's features depend on its ids and the goal alone, so a
    forward pass can look them up instead of computing them for every cell of every frame; the
    tables are made by the same layers, so the looked-up values are the computed ones."""
    encoder = params["params"]["GridEncoder_0"]
    n = NUM_OBJECT_IDS * NUM_COLOR_IDS * cfg.state_ids
    triples = jnp.stack(jnp.unravel_index(jnp.arange(n), (NUM_OBJECT_IDS, NUM_COLOR_IDS, cfg.state_ids)), -1)
    c = cfg.channels
    dense = lambda name, x, size, scope=encoder: nn.Dense(size).apply({"params": scope[name]}, x)  # noqa: E731
    scale, shift = jnp.split(dense("film", goals, 2 * c), 2, axis=-1)
    bow = lambda x: dense("bow", x, c)  # noqa: E731
    cell = lambda x: dense("cell", x, c)  # noqa: E731
    u = goals.shape[0]
    ids = jnp.broadcast_to(triples[None, :, None], (u, n, 1, 3))  # one "row" of cells per goal
    cells = _embed_cells(bow, cell, ids, scale, shift, cfg.state_ids)[:, :, 0]  # [U, N, c]
    if not cfg.plan_steps:
        return cells, None, None
    planner = encoder["RoutePlanner_0"]
    end = jax.nn.softplus(dense("end", cells, cfg.plan_channels, planner))
    enter = jax.nn.softplus(dense("enter", cells, cfg.plan_channels, planner)) + 0.1
    return cells, end, enter


def cell_ids(ids, state_ids: int):
    """[..., 3] cell ids -> [...] the index of the (object, colour, state) triple, as `cell_tables` rows."""
    return (ids[..., 0] * NUM_COLOR_IDS + ids[..., 1]) * state_ids + ids[..., 2]


AGENT_OBJECT_ID = 10  # minigrid's OBJECT_TO_IDX["agent"]


def window_offsets(radius: int):
    """[4, S, S, 2] world offsets of egocentric window cell (u, v), S = 2 * radius + 1, for each
    heading: u runs left to right across the agent's heading, v from behind it to ahead of it."""
    import numpy as np

    side = np.arange(-radius, radius + 1)
    u, v = np.meshgrid(side, side, indexing="ij")
    out = np.zeros((4, len(side), len(side), 2), np.int32)
    for d, (fx, fy) in enumerate(route.DIRECTIONS):
        rx, ry = -fy, fx  # the agent's right
        out[d, ..., 0], out[d, ..., 1] = u * rx + v * fx, u * ry + v * fy
    return out


def agent_cell(image):
    """ids [B, W, H, 3] of a whole grid -> the agent's x [B], y [B] and heading [B]."""
    b, _, h, _ = image.shape
    agent = image[..., 0] == AGENT_OBJECT_ID  # one cell each
    where = jnp.argmax(agent.reshape(b, -1), axis=-1)
    x, y = where // h, where % h
    return x, y, image[jnp.arange(b), x, y, 2] % 4


def egocentric_window(image, x, y, direction, radius: int):
    """ids [B, W, H, 3] of a whole grid and its agent's cell and heading (`agent_cell`) -> ids
    [B, S, S, 3] of the window around the agent, rotated to its heading (cells beyond the grid: 0,
    "unseen")."""
    offsets = jnp.asarray(window_offsets(radius))[direction]  # [B, S, S, 2]
    padded = jnp.pad(image, ((0, 0), (radius, radius), (radius, radius), (0, 0)))
    xs = x[:, None, None] + radius + offsets[..., 0]
    ys = y[:, None, None] + radius + offsets[..., 1]
    return padded[jnp.arange(image.shape[0])[:, None, None], xs, ys]
