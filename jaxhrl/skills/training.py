"""Training one policy (a skill, or a flat baseline) with recurrent PPO or A2C, optionally after
imitation of the BabyAI bot: the loop behind train/skills.py and train/flat.py.

A skill run without ``env`` follows its curriculum (`levels.SCENES`, the paper's Algorithm 2):
every log interval is one attempt, scored by the evaluation success rate on that level.
"""

from __future__ import annotations

import pathlib
import time
import zlib

import jax
import jax.numpy as jnp
import numpy as np
from flax import traverse_util
from minigrid.core.actions import Actions

from jaxhrl.env import envs, levels
from jaxhrl.env.vecenv import VecEnv
from jaxhrl.nets.actor_critic import ActorCritic
from jaxhrl.rl import agent, learners
from jaxhrl.rl.imitation import make_bc_update
from jaxhrl.rl.pipeline import training_steps
from jaxhrl.rl.rollout import RolloutCollector
from jaxhrl.runs.checkpoint import Checkpointer
from jaxhrl.runs.scaffold import Run
from jaxhrl.skills.config import PolicyTrainConfig, image_shape, network_config, read_config
from jaxhrl.skills import demos
from jaxhrl.skills.curriculum import Curriculum
from jaxhrl.skills.evaluation import evaluate
from jaxhrl.skills.expert import make_expert


def build(cfg: PolicyTrainConfig):
    """Network, jitted functions and a fresh train state for ``cfg``."""
    network = ActorCritic(network_config(cfg))
    if cfg.algo == "ppo":
        tx, update = learners.make_ppo_optimizer(cfg.ppo), learners.make_ppo_update(cfg.ppo)
    else:
        tx, update = learners.make_a2c_optimizer(cfg.a2c), learners.make_a2c_update(cfg.a2c)
    state = agent.init_train_state(network, tx, image_shape(cfg), jax.random.key(cfg.seed))
    return network, state, update, agent.make_act(network), agent.make_value(network)


def warm_start(state, cfg: PolicyTrainConfig):
    """``state`` with the parameters of ``cfg.warm_start.run``'s latest checkpoint, the pickup
    logit bias raised by ``cfg.warm_start.pickup_bias``; optimiser state and step stay fresh."""
    checkpointer = Checkpointer(cfg.warm_start.run / "checkpoints")
    params = with_added_modules(state.params, jax.tree.map(jnp.asarray, checkpointer.restore_params()))
    checkpointer.close()
    head = params["params"]["actor_out"]
    head = {**head, "bias": head["bias"].at[int(Actions.pickup)].add(cfg.warm_start.pickup_bias)}
    return state.replace(params={**params, "params": {**params["params"], "actor_out": head}})


def with_added_modules(fresh, restored):
    """``restored`` parameters, plus those of modules the new network adds (e.g. the route planner
    of --net.plan-steps), which keep their fresh initialisation. Every restored parameter must
    fit the new network as it is (ValueError otherwise): a warm start may add, never change."""
    new, old = traverse_util.flatten_dict(fresh), traverse_util.flatten_dict(restored)
    unfit = [k for k in old if k not in new or new[k].shape != old[k].shape]
    if unfit:
        raise ValueError(f"the warm start's parameters do not fit this --net: {'/'.join(unfit[0])} "
                         f"and {len(unfit) - 1} more")
    return traverse_util.unflatten_dict({**new, **old})


def clone_demos(cfg: PolicyTrainConfig, run: Run, network, state, act, host: dict):
    """Behaviour cloning on offline demonstrations (`demos`); one metrics line and checkpoint at
    its end, at frames = the demonstrations' frames. Returns (state, frames)."""
    im = cfg.imitation
    t0 = time.perf_counter()
    run.bar.set_description(f"{cfg.name} demonstrations")
    levels = list(im.demo_envs or [cfg.env])
    data = demos.load_or_generate(pathlib.Path(cfg.run_dir) / "demos.npz", levels, im.demo_frames, cfg.seed,
                                  im.demo_noise, cfg.view, im.demo_workers, noise_actions=im.demo_noise_actions)
    if im.dagger_frames:
        learner = (network.cfg, jax.device_get(state.params))
        driven = demos.load_or_generate(pathlib.Path(cfg.run_dir) / "dagger.npz", levels, im.dagger_frames,
                                        cfg.seed, 0.0, cfg.view, im.demo_workers, learner,
                                        learner_tag=str(cfg.warm_start.run or f"initialisation, seed {cfg.seed}"))
        data = demos.aggregate(data, driven)
    generated = time.perf_counter() - t0
    run.bar.set_description(f"{cfg.name} cloning")
    decay = (cfg.learner.lr, cfg.learner.max_grad_norm) if im.demo_lr_decay else None
    state, metrics = demos.clone(state, network, data, im.demo_epochs, im.demo_batch, cfg.seed, lr_decay=decay)
    frames = im.demo_frames + im.dagger_frames
    run.bar.update(frames)
    last = {"frames": frames, "updates": 0, "fps": round(frames / (time.perf_counter() - t0), 1), "env": cfg.env,
            "phase": "demonstrations", "bc/generate_s": round(generated, 1),
            "bc/clone_s": round(time.perf_counter() - t0 - generated, 1), **metrics}
    ev = evaluate(act, state.params, cfg.env, cfg.eval_episodes, cfg.net.memory, cfg.view, greedy=cfg.eval_greedy,
                  fast=cfg.fast_obs, obs=cfg.obs)
    last.update({f"eval/{k}": v for k, v in ev.items()})
    run.commit(state, {**host, "frames": frames}, last)
    run.bar.set_description(f"{cfg.name} {cfg.env}")
    return state, frames


def train(cfg: PolicyTrainConfig) -> dict:
    """Train until ``cfg.frames`` (or until the curriculum is done); returns the last metrics line."""
    network, state, update, act, value = build(cfg)
    learner = cfg.learner
    run = Run(cfg, desc=f"{cfg.name} {cfg.env or 'curriculum'}")
    fresh = {"frames": 0, "updates": 0, "episodes": {}, "curriculum": None}
    if cfg.warm_start.run is not None and not (cfg.resume and run.checkpointer.latest_step() is not None):
        state = warm_start(state, cfg)
    state, host, _ = run.start(state, fresh)
    curriculum = None
    if cfg.env is None:
        curriculum = Curriculum([[spec.env_id for spec in scene] for scene in levels.SCENES[cfg.skill]],
                                cfg.curriculum)
        if host["curriculum"]:
            curriculum.load_json(host["curriculum"])
    episodes = dict(host["episodes"])  # env id -> episodes started per env, so levels never repeat

    # A fixed seed fixes the whole run. A resumed run restarts its episodes (from the saved episode
    # counters) and folds its sampling key from the update count, so it is reproducible but not
    # bit-identical to an uninterrupted run.
    root = jax.random.key(cfg.seed + 1)
    act_key, update_key = jax.random.fold_in(root, 0), jax.random.fold_in(root, 1)  # separate streams

    def start(env_id: str, state, updates: int):
        stream = zlib.crc32(env_id.encode())
        vec = VecEnv(env_id, learner.num_envs, lambda i, e: envs.train_seed(cfg.seed, i, e, stream), cfg.view,
                     episodes=episodes.get(env_id), fast=cfg.fast_obs, obs=cfg.obs)
        imitating = frames < cfg.imitation.frames
        expert = None
        if imitating:
            expert = make_expert(cfg.imitation.expert, vec.envs, cfg.seed * 100_003 + updates, vec.cache,
                                 knows_region=cfg.obs != "view", time_limit_s=cfg.imitation.bot_time_limit)
            expert.fraction = cfg.imitation.expert_fraction(frames)
        collector = RolloutCollector(vec, act, value, learner.num_steps, learner.recurrence,
                                     cfg.net.memory, learner.gamma, jax.random.fold_in(act_key, updates), expert)
        steps = training_steps(state, collector, bc_update if imitating else rl_update,
                               lambda i: jax.random.fold_in(update_key, updates + i), overlap=cfg.overlap)
        return env_id, vec, collector, steps

    def next_env_id() -> str:
        if curriculum is None:
            return cfg.env
        if curriculum.done:  # only with then_hardest: the loop stops otherwise
            return curriculum.scenes[-1][-1]
        return curriculum.env_id

    bc_update = make_bc_update(cfg.imitation, learner) if cfg.imitation.frames else None
    # The critic warm-up: its first frames of PPO move the critic's head alone. Decided by the
    # frames done, so a resumed run picks the right update.
    im = cfg.imitation
    rl_start = max(im.frames, im.demo_frames + im.dagger_frames)  # the frames imitation takes
    warmup_end = rl_start + (cfg.ppo.critic_warmup if cfg.algo == "ppo" else 0)
    critic_update = learners.make_ppo_update(cfg.ppo, critic_only=True) if warmup_end > rl_start else None

    def warming_up(at: int) -> bool:
        return critic_update is not None and at < warmup_end

    def rl_update(state, rollout, key):
        return (critic_update if warming_up(frames) else update)(state, rollout, key)

    frames_per_update = learner.num_envs * learner.num_steps
    frames, updates = host["frames"], host["updates"]
    if cfg.imitation.demo_frames and frames == 0:  # the offline phase, once, before anything else
        state, frames = clone_demos(cfg, run, network, state, act, host)
    env_id, vec, collector, steps = start(next_env_id(), state, updates)
    last = {}
    t_log, frames_log = time.perf_counter(), frames
    next_log = (frames // cfg.log_interval + 1) * cfg.log_interval
    update_metrics = []

    def finished() -> bool:
        return frames >= cfg.frames or bool(curriculum and curriculum.done and not cfg.curriculum.then_hardest)

    try:
        while not finished():
            imitating = collector.expert is not None
            state, metrics = next(steps)
            update_metrics.append(metrics)
            frames += frames_per_update
            updates += 1
            run.bar.update(frames_per_update)
            if imitating:
                collector.expert.fraction = cfg.imitation.expert_fraction(frames)
            phase_over = imitating and frames >= cfg.imitation.frames
            if frames < next_log and frames < cfg.frames and not phase_over:
                continue
            fps = (frames - frames_log) / (time.perf_counter() - t_log)
            # the phase of the interval's last update
            phase = "critic warm-up" if warming_up(frames - frames_per_update) else cfg.algo
            last = {"frames": frames, "updates": updates, "fps": round(fps, 1), "env": env_id,
                    "phase": "imitation" if imitating else phase}
            last.update(collector.stats.pop())
            if imitating:
                last.update(collector.expert.stats())
            last.update({f"loss/{k}": float(np.mean(v)) for k, v in
                         jax.tree.map(lambda *x: np.stack(x), *jax.device_get(update_metrics)).items()})
            ev = evaluate(act, state.params, env_id, cfg.eval_episodes, cfg.net.memory, cfg.view,
                          greedy=cfg.eval_greedy, fast=cfg.fast_obs, obs=cfg.obs)
            last.update({f"eval/{k}": v for k, v in ev.items()})
            episodes[env_id] = vec.episodes.tolist()
            if curriculum and not curriculum.done:
                last.update({"curriculum/scene": curriculum.scene, "curriculum/level": curriculum.level})
                last["curriculum/event"] = curriculum.update(ev["success_rate"])
            run.commit(state, {"frames": frames, "updates": updates, "episodes": episodes,
                               "curriculum": curriculum.to_json() if curriculum else None}, last)
            run.bar.set_postfix(success=f"{ev['success_rate']:.2f}", ret=f"{ev['return_mean']:.2f}")
            if not finished() and (next_env_id() != env_id or phase_over):
                steps.close()
                env_id, vec, collector, steps = start(next_env_id(), state, updates)
            update_metrics = []
            next_log = (frames // cfg.log_interval + 1) * cfg.log_interval
            t_log, frames_log = time.perf_counter(), frames
    finally:
        steps.close()
        run.close()
    return last or run.last_line()  # nothing done: a resumed, finished run reports its last line


def load_policy(run_dir):
    """(config, network, params, act) of a run's latest checkpoint, for evaluation."""
    cfg = read_config(run_dir)
    network = ActorCritic(network_config(cfg))
    checkpointer = Checkpointer(pathlib.Path(run_dir) / "checkpoints")
    params = checkpointer.restore_params()
    checkpointer.close()
    return cfg, network, params, agent.make_act(network)
