"""Training one skill with recurrent PPO (or A2C) on one fixed level: the loop behind train/skills.py."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
import zlib
from typing import Literal

import jax
import numpy as np
import tqdm
from minigrid.core.actions import Actions

from jaxhrl import agent, envs, learners, levels
from jaxhrl.bot_expert import BotExpert
from jaxhrl.checkpoint import Checkpointer
from jaxhrl.curriculum import Curriculum, CurriculumConfig
from jaxhrl.evaluation import evaluate
from jaxhrl.metrics import MetricsWriter, last_line
from jaxhrl.networks import ActorCritic, NetworkConfig
from jaxhrl.pipeline import training_steps
from jaxhrl.rollout import RolloutCollector
from jaxhrl.vecenv import VecEnv

SKILLS = ("goto", "open", "pickup", "unlock")
FLAT = "flat"  # the "skill" name of a flat baseline run (train/flat.py): one policy for the whole level


@dataclasses.dataclass(frozen=True)
class WarmStartConfig:
    run: pathlib.Path | None = None
    """Start a new run from the latest parameters of another run with the same --net (e.g.
    skills/goto for pickup); the optimiser starts fresh and frames count from 0."""
    pickup_bias: float = 0.0
    """Added to the pickup action's logit bias after loading. Goto's weights, told "pick up the
    X Y", walk up to X Y (89% of 2x2 far episodes) but never press pickup; +6 makes them press
    it (6% success, but on other objects too; PPO did not untangle that: skills/README.md)."""


@dataclasses.dataclass(frozen=True)
class SkillTrainConfig:
    skill: Literal["goto", "open", "pickup", "unlock", "flat"]
    """Which skill this run trains (names the checkpoint; the planner looks skills up by it);
    "flat": a flat baseline policy for the whole level (needs --env; see train/flat.py)."""
    run_dir: pathlib.Path
    """Output folder: metrics.jsonl, tensorboard/, checkpoints/, config.json."""
    env: str | None = None
    """Gymnasium id of one level to train on, e.g. BabyAI-GoToObj-v0; omit it to train over the
    skill's curriculum of JaxHRL levels (jaxhrl/levels.py)."""
    frames: int = 300_000
    """Environment frames to train for, F_max for the curriculum (with --resume: the new total)."""
    seed: int = 1
    """Seeds parameters, action sampling and every training episode's level."""
    algo: Literal["ppo", "a2c"] = "ppo"
    """Learner: recurrent PPO (Adam) or A2C (RMSprop)."""
    view: int = 11
    """Side of the egocentric partial view (odd)."""
    obs: Literal["view", "full"] = "view"
    """What the policy sees: the egocentric view, or the full grid [W, H, 3] in minigrid's
    FullyObsWrapper style (the paper's flat baselines; needs --env)."""
    log_interval: int = 25_600
    """Frames between log lines; each line comes with an evaluation and a checkpoint."""
    eval_episodes: int = 100
    """Held-out evaluation episodes per log interval."""
    eval_greedy: bool = False
    """Evaluate the argmax policy instead of the sampled one that is trained (greedy recurrent
    policies can loop: on GoToLocal greedy success lagged sampled success by ~0.25 here)."""
    resume: bool = False
    """Continue from the latest checkpoint in run_dir (its saved config wins, except frames)."""
    progress: bool = True
    """Show a progress bar on stderr."""
    overlap: bool = False
    """Collect the next rollout while the update runs (both cores busy; one-update policy lag)."""
    fast_obs: bool = True
    """Vectorised, bit-identical observations instead of minigrid's pure-Python code."""
    ppo: learners.PPOConfig = learners.PPOConfig()
    imitation: learners.ImitationConfig = learners.ImitationConfig()
    """Optional warm start by imitation of the BabyAI bot (off by default), then --algo."""
    a2c: learners.A2CConfig = learners.A2CConfig()
    net: NetworkConfig = NetworkConfig()
    curriculum: CurriculumConfig = CurriculumConfig()
    warm_start: WarmStartConfig = WarmStartConfig()

    @property
    def learner(self):
        return self.ppo if self.algo == "ppo" else self.a2c


def config_to_json(cfg: SkillTrainConfig) -> dict:
    out = dataclasses.asdict(cfg)
    out["run_dir"] = str(cfg.run_dir)
    out["warm_start"]["run"] = None if cfg.warm_start.run is None else str(cfg.warm_start.run)
    return out


def config_from_json(data: dict) -> SkillTrainConfig:
    data = dict(data)
    data["run_dir"] = pathlib.Path(data["run_dir"])
    data["ppo"] = learners.PPOConfig(**data["ppo"])
    data["a2c"] = learners.A2CConfig(**data["a2c"])
    data["curriculum"] = CurriculumConfig(**data.get("curriculum", {}))
    data["imitation"] = learners.ImitationConfig(**data.get("imitation", {}))
    warm = dict(data.get("warm_start", {}))
    warm["run"] = None if warm.get("run") is None else pathlib.Path(warm["run"])
    data["warm_start"] = WarmStartConfig(**warm)
    data["net"] = NetworkConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["net"].items()})
    return SkillTrainConfig(**data)


def network_config(cfg: SkillTrainConfig) -> NetworkConfig:
    """cfg.net, with the 4 state ids the full observation's agent cell (direction 0..3) needs."""
    if cfg.obs == "full":
        return dataclasses.replace(cfg.net, state_ids=max(cfg.net.state_ids, 4))
    return cfg.net


def image_shape(cfg: SkillTrainConfig) -> tuple[int, int]:
    """(width, height) of the policy's image: the view, or the level's grid for the full observation."""
    if cfg.obs == "full":
        env = envs.make_env(cfg.env, cfg.view)
        return env.width, env.height
    return cfg.view, cfg.view


def build(cfg: SkillTrainConfig):
    """Network, jitted functions and a fresh train state for ``cfg``."""
    network = ActorCritic(network_config(cfg))
    if cfg.algo == "ppo":
        tx, update = learners.make_ppo_optimizer(cfg.ppo), learners.make_ppo_update(cfg.ppo)
    else:
        tx, update = learners.make_a2c_optimizer(cfg.a2c), learners.make_a2c_update(cfg.a2c)
    state = agent.init_train_state(network, tx, image_shape(cfg), jax.random.key(cfg.seed))
    return network, state, update, agent.make_act(network), agent.make_value(network)


def read_config(run_dir) -> SkillTrainConfig:
    return config_from_json(json.loads((pathlib.Path(run_dir) / "config.json").read_text()))


def warm_start(state, cfg: SkillTrainConfig):
    """``state`` with the parameters of ``cfg.warm_start.run``'s latest checkpoint, the pickup
    logit bias raised by ``cfg.warm_start.pickup_bias``; optimiser state and step stay fresh."""
    source = read_config(cfg.warm_start.run)
    _, like, *_ = build(source)  # the source's own optimiser: its checkpoint restores into it
    checkpointer = Checkpointer(pathlib.Path(cfg.warm_start.run) / "checkpoints")
    params = checkpointer.restore(like)[0].params
    checkpointer.close()
    head = params["params"]["actor_out"]
    head = {**head, "bias": head["bias"].at[int(Actions.pickup)].add(cfg.warm_start.pickup_bias)}
    return state.replace(params={**params, "params": {**params["params"], "actor_out": head}})


def train(cfg: SkillTrainConfig) -> dict:
    """Train until ``cfg.frames`` (or until the curriculum is done); returns the last metrics line.

    With ``cfg.env`` None the skill's curriculum (`levels.SCENES`, Algorithm 2) picks the level:
    every log interval is one attempt, scored by the evaluation success rate on that level.
    """
    run_dir = pathlib.Path(cfg.run_dir)
    network, state, update, act, value = build(cfg)
    learner = cfg.learner
    checkpointer = Checkpointer(run_dir / "checkpoints")
    host = {"frames": 0, "updates": 0, "episodes": {}, "curriculum": None}
    if cfg.resume and checkpointer.latest_step() is not None:
        state, host = checkpointer.restore(state)
    elif cfg.warm_start.run is not None:
        state = warm_start(state, cfg)
    (run_dir / "config.json").write_text(json.dumps(config_to_json(cfg), indent=2) + "\n")
    writer = MetricsWriter(run_dir, resume_frames=host["frames"] if cfg.resume else None)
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
            expert = BotExpert(vec.envs, seed=cfg.seed * 100_003 + updates,
                               time_limit_s=cfg.imitation.bot_time_limit,
                               cache=vec.cache if cfg.obs == "view" else None)
            expert.fraction = cfg.imitation.expert_fraction(frames)
        collector = RolloutCollector(vec, act, value, learner.num_steps, learner.recurrence,
                                     cfg.net.memory, learner.gamma, jax.random.fold_in(act_key, updates), expert)
        steps = training_steps(state, collector, bc_update if imitating else update,
                               lambda i: jax.random.fold_in(update_key, updates + i), overlap=cfg.overlap)
        return env_id, vec, collector, steps

    def next_env_id() -> str:
        if curriculum is None:
            return cfg.env
        if curriculum.done:  # only with then_hardest: the loop stops otherwise
            return curriculum.scenes[-1][-1]
        return curriculum.env_id

    bc_update = learners.make_bc_update(cfg.imitation, learner) if cfg.imitation.frames else None
    frames_per_update = learner.num_envs * learner.num_steps
    frames, updates = host["frames"], host["updates"]
    env_id, vec, collector, steps = start(next_env_id(), state, updates)
    bar = tqdm.tqdm(total=cfg.frames, initial=frames, unit="frame", disable=not cfg.progress,
                    dynamic_ncols=True, desc=f"{cfg.skill} {cfg.env or 'curriculum'}")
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
            bar.update(frames_per_update)
            if imitating:
                collector.expert.fraction = cfg.imitation.expert_fraction(frames)
            phase_over = imitating and frames >= cfg.imitation.frames
            if frames < next_log and frames < cfg.frames and not phase_over:
                continue
            fps = (frames - frames_log) / (time.perf_counter() - t_log)
            last = {"frames": frames, "updates": updates, "fps": round(fps, 1), "env": env_id,
                    "phase": "imitation" if imitating else cfg.algo}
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
            checkpointer.save(updates, state, {"frames": frames, "updates": updates, "episodes": episodes,
                                               "curriculum": curriculum.to_json() if curriculum else None})
            writer.write(last)
            bar.set_postfix(success=f"{ev['success_rate']:.2f}", ret=f"{ev['return_mean']:.2f}")
            if not finished() and (next_env_id() != env_id or phase_over):
                steps.close()
                env_id, vec, collector, steps = start(next_env_id(), state, updates)
            update_metrics = []
            next_log = (frames // cfg.log_interval + 1) * cfg.log_interval
            t_log, frames_log = time.perf_counter(), frames
    finally:
        steps.close()
        bar.close()
        writer.close()
        checkpointer.close()
    return last or last_line(run_dir)  # nothing done: a resumed, finished run reports its last line


def load_policy(run_dir):
    """(config, network, params, act) of a run's latest checkpoint, for evaluation."""
    run_dir = pathlib.Path(run_dir)
    cfg = read_config(run_dir)
    network, state, _, act, _ = build(cfg)
    checkpointer = Checkpointer(run_dir / "checkpoints")
    state, _ = checkpointer.restore(state)
    checkpointer.close()
    return cfg, network, state.params, act
