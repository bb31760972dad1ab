"""The BabyAI "basic" actor-critic as pure Flax (Linen) modules.

Two formulation choices come from measurements on a 2-core CPU (docs/design.md):

* 2x2 convolutions are written as "four shifted slices, concatenated, then Dense" (`Conv2x2`).
  XLA:CPU convolutions inside ``lax.scan`` (our PPO epochs/minibatches) are 5-35x slower than
  outside it; the patch form is numerically the same conv and fast in and out of loops.
* The goal GRU runs once per *distinct* mission (a table gathered by a per-frame index), not per
  frame: the goal is constant within an episode, and the per-frame GRU dominated a prototype's
  update. Acting runs it on the step's missions, trimmed to a bucketed length.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Literal

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxhrl.env import route, vocab
from jaxhrl.nets.route_planner import RoutePlanner

NUM_ACTIONS = 7  # left, right, forward, pickup, drop, toggle, done
NUM_OBJECT_IDS, NUM_COLOR_IDS, NUM_STATE_IDS = 11, 6, 3  # minigrid's id ranges


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    id_embed: int = 0
    """Embedding width of each of the object, colour and state ids (concatenated: 3x), or 0:
    one-hot ids (20 channels) straight into the first conv (the default: faster here, and an
    embedding followed by a linear conv is a low-rank case of it; docs/design.md)."""
    conv: tuple[int, ...] = (16, 32, 64)
    """Channels of the three 2x2 convs (max-pool 2 after the first), as in BabyAI's basic model."""
    memory: int = 128
    """LSTM units (the original used the image size, 576 at 11x11: ~7x the LSTM FLOPs); 0: no
    memory, the heads read the image features (for a policy that sees the whole grid)."""
    word_embed: int = 32
    """Word embedding width of the goal encoder."""
    goal: int = 128
    """Goal GRU units."""
    head: int = 64
    """Hidden units of the actor and critic heads."""
    film: bool = False
    """basic: also condition the image features on the goal before the memory (FiLM: per-channel
    scale and shift of the last conv's output from the goal embedding, as BabyAI's own models do).
    Off: rl-starter-files' / the paper's basic model, where the goal only meets the LSTM's output."""
    arch: Literal["basic", "bow_film", "grid"] = "basic"
    """basic: the paper's image encoder (2x2 convs over one-hot ids, --net.conv). bow_film: BabyAI
    1.1's: a learned embedding per cell attribute summed per cell (bag of words), a 3x3 conv, then
    --net.film-blocks residual 3x3-conv blocks FiLM-conditioned on the goal, no pooling before
    them, one 2x2 max-pool after; then the same LSTM memory and heads. grid: for the whole grid
    (`envs.grid_image`): see `GridEncoder`."""
    channels: int = 32
    """bow_film: width of the cell embedding and of every 3x3 conv."""
    film_blocks: int = 2
    """bow_film: residual FiLM blocks."""
    window: int = 5
    """grid: radius of the egocentric window read beside the whole grid (side 2 * window + 1)."""
    plan_steps: int = 0
    """grid: relaxations of the learned route planner (`route_planner`; about the longest route
    it can follow, in cells), or 0: none (the shipped skills)."""
    plan_grad_steps: int = 8
    """grid: relaxations the planner's gradient goes through (the last ones; `route_planner.relax`)."""
    plan_channels: int = 4
    """grid: distance maps the route planner learns (e.g. to the key and to the door)."""
    plan_radius: int = 2
    """grid: radius of the egocentric window in which the planner's distances are read."""
    state_ids: int = NUM_STATE_IDS
    """Ids of the state channel: 3 in minigrid's encoding; the full observation (FullyObsWrapper
    style, `envs.full_image`) writes the agent's direction 0..3 there, so it needs 4."""


class Conv2x2(nn.Module):
    """VALID 2x2 convolution as shifted slices + Dense (see module docstring for why)."""

    features: int

    @nn.compact
    def __call__(self, x):  # [B, W, H, C] -> [B, W-1, H-1, features]
        patches = jnp.concatenate(
            [x[:, :-1, :-1], x[:, :-1, 1:], x[:, 1:, :-1], x[:, 1:, 1:]], axis=-1
        )
        return nn.Dense(self.features)(patches)


def max_pool2(x):
    """2x2 max-pool, stride 2, floor (drops an odd last row/column like PyTorch's MaxPool2d)."""
    b, w, h, c = x.shape
    x = x[:, : w // 2 * 2, : h // 2 * 2]
    return x.reshape(b, w // 2, 2, h // 2, 2, c).max(axis=(2, 4))


class ImageEncoder(nn.Module):
    """uint8 ids [B, V, V, 3] -> features [B, F]; the ids are embedded, not fed as numbers."""

    cfg: NetworkConfig

    @nn.compact
    def __call__(self, image, goal=None):
        """``goal`` [B, G]: FiLM-modulates the last conv's channels (only with cfg.film)."""
        image = image.astype(jnp.int32)
        e = self.cfg.id_embed
        sizes = {"object": NUM_OBJECT_IDS, "color": NUM_COLOR_IDS, "state": self.cfg.state_ids}
        if e:
            parts = [nn.Embed(n, e, name=name)(image[..., c]) for c, (name, n) in enumerate(sizes.items())]
        else:
            parts = [jax.nn.one_hot(image[..., c], n) for c, n in enumerate(sizes.values())]
        x = jnp.concatenate(parts, axis=-1)  # [B, V, V, 3e] or [B, V, V, 20]
        for i, features in enumerate(self.cfg.conv):
            x = Conv2x2(features)(x)
            if goal is not None and i == len(self.cfg.conv) - 1:
                scale, shift = jnp.split(nn.Dense(2 * features, name="film")(goal), 2, axis=-1)
                x = x * (1.0 + scale[:, None, None]) + shift[:, None, None]
            x = nn.relu(x)
            if i == 0:
                x = max_pool2(x)
        return x.reshape(x.shape[0], -1)


class Conv3x3(nn.Module):
    """SAME 3x3 convolution as nine shifted slices + Dense (the `Conv2x2` form, for the same reason)."""

    features: int

    @nn.compact
    def __call__(self, x):  # [B, W, H, C] -> [B, W, H, features]
        w, h = x.shape[1:3]
        padded = jnp.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)))
        patches = jnp.concatenate([padded[:, i:i + w, j:j + h] for i in range(3) for j in range(3)], axis=-1)
        return nn.Dense(self.features)(patches)


class BowFilmEncoder(nn.Module):
    """uint8 ids [B, V, V, 3] and goal [B, G] -> features [B, F] (BabyAI 1.1's encoder, see
    `NetworkConfig.arch`). The bag-of-words embedding is one Dense over the concatenated one-hot
    ids: the sum of one learned vector per attribute value, without an embedding gather (slow in
    the backward pass on XLA:CPU)."""

    cfg: NetworkConfig

    @nn.compact
    def __call__(self, image, goal):
        image = image.astype(jnp.int32)
        sizes = (NUM_OBJECT_IDS, NUM_COLOR_IDS, self.cfg.state_ids)
        onehot = jnp.concatenate([jax.nn.one_hot(image[..., c], n) for c, n in enumerate(sizes)], axis=-1)
        c = self.cfg.channels
        x = nn.relu(Conv3x3(c, name="stem")(nn.Dense(c, name="bow")(onehot)))
        for i in range(self.cfg.film_blocks):
            scale, shift = jnp.split(nn.Dense(2 * c, name=f"film_{i}")(goal), 2, axis=-1)
            y = Conv3x3(c, name=f"block_{i}")(x)
            x = x + nn.relu(y * (1.0 + scale[:, None, None]) + shift[:, None, None])  # residual FiLM
        return max_pool2(x).reshape(x.shape[0], -1)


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
    acting: bool = False  # forward only (`route_planner.relax_until_converged`)

    @nn.compact
    def __call__(self, image, goal, goal_index=None, tables=None):
        """``tables`` (acting only, with each frame's ``goal_index`` [B]): `cell_tables` of these
        parameters, which replace the per-cell layers by a lookup."""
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
        if tables is not None:  # looked up straight into the relaxation's [W, H, B, C] layout
            ids = jnp.transpose(cell_ids(image, self.cfg.state_ids), (1, 2, 0))
            costs = tables[1][rows[None, None], ids], tables[2][rows[None, None], ids]
        return features, planner(cells, jnp.stack([x, y], -1), offsets, costs)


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
    gradient needs (`route_planner.relax_until_converged`)."""

    @nn.compact
    def __call__(self, carry, image, goal_tokens, goal_mask, goal_index, reset, goal=None, tables=None):
        """``goal`` [T, B, G]: the goals' encodings, already computed (`encode_goals`), instead
        of running the goal encoder over the table (the same numbers: it is what runs here).
        ``tables``: the grid encoder's `cell_tables` for the goal table (acting, arch grid)."""
        t, b = image.shape[:2]
        if goal is None:
            goal = GoalEncoder(self.cfg)(goal_tokens, goal_mask)[goal_index]  # [T, B, G]
        frames = image.reshape(t * b, *image.shape[2:])
        plan = None
        if self.cfg.arch == "bow_film":
            features = BowFilmEncoder(self.cfg)(frames, goal.reshape(t * b, -1))
        elif self.cfg.arch == "grid":
            features, plan = GridEncoder(self.cfg, self.acting)(frames, goal.reshape(t * b, -1),
                                                                goal_index.reshape(-1), tables)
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
