"""Offline demonstrations of the shortest-route expert, and behaviour cloning over them.

The first phase of a whole-grid skill's imitation (``--imitation.demo-frames``): the expert
(`env.route`) drives ``num_envs`` envs of the level, taking a random move instead of its own with
probability ``noise`` (its label stays its own), so the demonstrations also cover states just off
its route, the ones a learner drifts into; with ``noise_actions`` 6 the random action may also be
a pickup, drop or toggle, whose undoing the expert then shows. Generation runs in ``workers``
processes, each with its own seed stream; the set is kept in the run folder (``demos.npz``) so a
resumed run does not regenerate it. Cloning is several epochs of shuffled minibatches of single
frames (the expert is Markov and the network has no memory, so frames need not come in
sequences), with a held-out slice of the set for the accuracy.

``learner`` turns a generation into one round of DAgger with aggregation: a policy (the run's
warm start) drives instead of the expert, its actions sampled as at evaluation, and the expert
labels every state it reaches: the states a cloned policy drifts into, which the expert's own
demonstrations rarely visit. Cloning then runs on both sets together, so nothing the first set
taught is traded for them. (Measured on the whole-grid skills: it raised their accuracy on
their own states but not their success; docs/skills.md.)
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import pathlib
import zlib

import numpy as np

from jaxhrl.env import envs, grammar, route

MOVES = 3  # left, right, forward: the noise moves


def generate(env_id: str, frames: int, seed: int, noise: float, canvas: int, num_envs: int = 32,
             learner: tuple | None = None, noise_actions: int = MOVES) -> dict:
    """``frames`` labelled frames (image uint8 [F, canvas, canvas, 3], goal [F], action [F]) of
    the route expert driving ``env_id`` on training seeds of stream ``seed``; unlabelled states
    (no route) are skipped, their action drawn at random. ``noise_actions``: the random action is
    one of minigrid's first that many (3: the moves). ``learner`` = (network config, params):
    that policy drives instead (its own seed stream), the expert only labels."""
    from jaxhrl.env.vecenv import VecEnv

    stream = zlib.crc32(f"{'dagger' if learner else 'demos'} {env_id}".encode())
    vec = VecEnv(env_id, num_envs, lambda i, e: envs.train_seed(seed, i, e, stream), canvas, obs="grid")
    obs = vec.reset()
    rng = np.random.default_rng(seed)
    drive = None if learner is None else _learner_driver(*learner, num_envs, seed)
    reset = np.ones(num_envs, bool)
    # Each env's distance maps are kept while its grid is unchanged (the agent is not part of
    # it): the expert's breadth-first searches then run when a door opens, an object moves or an
    # episode starts, not on every frame, and its labels are the same.
    routes = [route.RouteCache() for _ in range(num_envs)]
    images, goals, actions = [], [], []
    kept = 0
    while kept < frames:
        goal = [route.goal_of(env) for env in vec.envs]
        label = np.array([route.env_action(env, g, vec.cache.full_grid(i), routes[i]) for i, (env, g) in
                          enumerate(zip(vec.envs, goal))], np.int32)
        ok = label >= 0
        images.append(obs.image[ok])
        goals.append(np.array(goal, np.int32)[ok])
        actions.append(label[ok])
        kept += int(ok.sum())
        noisy = rng.random(num_envs) < noise
        random_action = rng.integers(0, noise_actions, num_envs)  # moves only: the stream of before
        if drive is None:
            move = np.where(noisy | ~ok, random_action, label)
        else:
            move = np.where(noisy, random_action, drive(obs, reset))
        step = vec.step(move)
        obs, reset = step.obs, step.terminated | step.truncated
    return {name: np.concatenate(parts)[:frames] for name, parts in
            (("image", images), ("goal", goals), ("action", actions))}


def _learner_driver(net_cfg, params, num_envs: int, seed: int):
    """``drive(obs, reset) -> actions [N]``: the policy's sampled actions; ``reset`` marks the
    envs whose episode just started (their memory, if the network has one, starts afresh)."""
    import jax

    from jaxhrl.env import vocab
    from jaxhrl.nets.actor_critic import ActorCritic, ResetLSTM
    from jaxhrl.rl import agent

    act = agent.make_act(ActorCritic(net_cfg))
    state = {"carry": ResetLSTM.initial_carry(num_envs, net_cfg.memory), "key": jax.random.key(seed)}

    def drive(obs, reset):
        tokens, mask = vocab.trim(obs.tokens, obs.mask)
        action, _, _, state["carry"], state["key"] = act(params, state["carry"], obs.image, tokens, mask, reset,
                                                          state["key"], False)
        return np.asarray(action)

    return drive


def generate_parallel(env_id: str, frames: int, seed: int, noise: float, canvas: int, workers: int,
                      learner: tuple | None = None, noise_actions: int = MOVES) -> dict:
    """`generate` split over ``workers`` processes (seeds ``seed * 1000 + k``), concatenated."""
    if workers <= 1:
        return generate(env_id, frames, seed * 1000, noise, canvas, learner=learner, noise_actions=noise_actions)
    shares = _split(frames, workers)
    ctx = multiprocessing.get_context("spawn")  # no forked JAX runtime in the workers
    with concurrent.futures.ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        parts = list(pool.map(generate, [env_id] * workers, shares, [seed * 1000 + k for k in range(workers)],
                              [noise] * workers, [canvas] * workers, [32] * workers, [learner] * workers,
                              [noise_actions] * workers))
    return _concatenate(parts)


def _split(frames: int, parts: int) -> list[int]:
    """``frames`` in ``parts`` near-equal shares, the larger ones first."""
    return [frames // parts + (k < frames % parts) for k in range(parts)]


def _concatenate(parts: list[dict]) -> dict:
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


def generate_mixture(env_ids: list[str], frames: int, seed: int, noise: float, canvas: int, workers: int,
                     learner: tuple | None = None, noise_actions: int = MOVES) -> dict:
    """`generate_parallel` on each level of ``env_ids`` in turn, ``frames`` split equally."""
    shares = _split(frames, len(env_ids))
    return _concatenate([generate_parallel(env_id, share, seed, noise, canvas, workers, learner, noise_actions)
                         for env_id, share in zip(env_ids, shares)])


def load_or_generate(path: pathlib.Path, env_ids: list[str], frames: int, seed: int, noise: float, canvas: int,
                     workers: int, learner: tuple | None = None, learner_tag: str = "",
                     noise_actions: int = MOVES) -> dict:
    """The demonstration set at ``path`` if it is the one asked for, else a new one saved there
    (written to a temporary name first: a kill never leaves half a file under ``path``).
    ``learner_tag`` names the driving policy (its run and step), so that a set driven by another
    policy is not taken for this one."""
    meta = [" ".join(env_ids), str(frames), str(seed), str(noise), str(canvas), str(max(workers, 1))]
    meta += [f"noise actions {noise_actions}"] if noise_actions != MOVES else []  # sets saved before it stay valid
    meta = np.array(meta + ([f"learner {learner_tag}"] if learner is not None else []))
    if path.exists():
        with np.load(path) as saved:
            if saved["meta"].tolist() == meta.tolist():
                return {key: saved[key] for key in ("image", "goal", "action")}
    demos = generate_mixture(env_ids, frames, seed, noise, canvas, workers, learner, noise_actions)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, meta=meta, **demos)
    tmp.replace(path)
    return demos


def goal_table() -> tuple[np.ndarray, np.ndarray]:
    """Tokens and mask [48, L] of every grammar goal: a frame's goal index indexes this table."""
    tokens, masks = zip(*(envs.tokenize_mission(c.text) for c in grammar.CHOICES))
    return np.stack(tokens), np.stack(masks)


def make_bc_step(network):
    """Jitted ``step(state, image [B, W, H, 3], goal [B], action [B]) -> (state, metrics)``: one
    cross-entropy step on single frames; and ``accuracy(params, image, goal, action)``."""
    import jax
    import jax.numpy as jnp
    import optax

    from jaxhrl.env import vocab
    from jaxhrl.nets.actor_critic import ResetLSTM

    tokens, mask = vocab.trim(*goal_table())

    def logits_of(params, image, goal):
        b = image.shape[0]
        _, logits, _ = network.apply(params, ResetLSTM.initial_carry(b, network.cfg.memory), image[None],
                                     tokens, mask, goal[None], jnp.ones((1, b), bool))
        return logits[0]

    def loss(params, image, goal, action):
        logits = logits_of(params, image, goal)
        nll = optax.softmax_cross_entropy_with_integer_labels(logits, action).mean()
        return nll, (logits.argmax(-1) == action).mean()

    @jax.jit
    def step(state, image, goal, action):
        (nll, acc), grads = jax.value_and_grad(loss, has_aux=True)(state.params, image, goal, action)
        return state.apply_gradients(grads=grads), {"bc/loss": nll, "bc/train_accuracy": acc}

    @jax.jit
    def accuracy(params, image, goal, action):
        return loss(params, image, goal, action)[1]

    return step, accuracy


def cosine_optimizer(lr: float, max_grad_norm: float, steps: int):
    """Adam (after gradient clipping) whose learning rate falls from ``lr`` to 0 by a cosine over
    ``steps``: the last epochs of cloning take small steps, where a constant rate keeps the
    accuracy jittering around its plateau."""
    import optax

    return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.adam(optax.cosine_decay_schedule(lr, steps)))


def clone(state, network, demos: dict, epochs: int, batch: int, seed: int, held_out: float = 0.05,
          progress=None, lr_decay: tuple[float, float] | None = None):
    """``epochs`` of behaviour cloning on ``demos``; returns (state, metrics of the last epoch
    with the held-out accuracy after every epoch). ``lr_decay`` = (lr, max_grad_norm): clone with
    `cosine_optimizer` instead of ``state``'s optimizer, whose state is handed back untouched."""
    import jax

    step, accuracy = make_bc_step(network)
    n = len(demos["action"])
    test = max(int(n * held_out), 1)
    rng = np.random.default_rng(seed)
    order = rng.permutation(n)
    test_idx, train_idx = order[:test], order[test:]
    online = state
    if lr_decay is not None:
        tx = cosine_optimizer(*lr_decay, max(epochs * (len(train_idx) // batch), 1))
        state = state.replace(tx=tx, opt_state=tx.init(state.params))
    curve, metrics = [], {}
    for _ in range(epochs):
        perm = rng.permutation(train_idx)
        for i in range(0, len(perm) - batch + 1, batch):
            j = np.sort(perm[i:i + batch])
            state, metrics = step(state, demos["image"][j], demos["goal"][j], demos["action"][j])
            if progress is not None:
                progress(batch)
        curve.append(_accuracy(accuracy, state.params, demos, test_idx))
    if lr_decay is not None:
        state = online.replace(params=state.params)
    out = {k: float(v) for k, v in jax.device_get(metrics).items()}
    out.update({"bc/held_out_accuracy": curve[-1], "bc/held_out_curve": curve, "bc/demo_frames": n,
                "bc/epochs": epochs})
    if "learner_driven" in demos:  # the held-out slice split by who drove: the expert, the learner
        driven = demos["learner_driven"][test_idx]
        out["bc/held_out_accuracy_expert_driven"] = _accuracy(accuracy, state.params, demos, test_idx[~driven])
        out["bc/held_out_accuracy_learner_driven"] = _accuracy(accuracy, state.params, demos, test_idx[driven])
    return state, out


def _accuracy(accuracy, params, demos: dict, idx: np.ndarray, chunk: int = 1024) -> float | None:
    """Fraction of the frames ``idx`` of ``demos`` where the policy's likeliest action is the label."""
    if len(idx) == 0:
        return None
    hits = sum(float(accuracy(params, demos["image"][idx[k:k + chunk]], demos["goal"][idx[k:k + chunk]],
                              demos["action"][idx[k:k + chunk]])) * len(idx[k:k + chunk])
               for k in range(0, len(idx), chunk))
    return round(hits / len(idx), 4)


def aggregate(expert_driven: dict, learner_driven: dict) -> dict:
    """One set of both (DAgger's aggregation), with ``learner_driven`` [F] bool marking the second."""
    both = _concatenate([expert_driven, learner_driven])
    both["learner_driven"] = np.arange(len(both["action"])) >= len(expert_driven["action"])
    return both
