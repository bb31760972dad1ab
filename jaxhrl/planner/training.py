"""Training the DQN planner over options (optionally taught by an LLM or the bot): the loop
behind train/planner.py.

Per host iteration: the envs waiting for a decision get an epsilon-greedy choice (one jitted
Q call); when an env's option starts and the teacher's rate limit allows, its state is offered to
the teacher (which never blocks); every env runs one frame of its skill (one jitted call); every
finished option becomes a transition (n-step over options), and each is followed by
``updates_per_option`` jitted gradient steps on uniform replay batches, into which the teacher's
labels for the sampled states are merged as arrays (label, has-label) just before the call.
"""

from __future__ import annotations

import concurrent.futures
import pathlib
import time

import jax
import numpy as np

from jaxhrl.env import envs, grammar
from jaxhrl.env.vecenv import VecEnv
from jaxhrl.nets.planner import PlannerNet
from jaxhrl.planner import dqn, qfilter
from jaxhrl.planner.config import PlannerTrainConfig
from jaxhrl.planner.evaluation import decision_inputs, evaluate_planner, greedy_choices, greedy_dqn
from jaxhrl.planner.heads import HeadSelector
from jaxhrl.planner.learner import Learner, grid_shape
from jaxhrl.planner.options import OptionRunner
from jaxhrl.planner.replay import NStep, ReplayBuffer
from jaxhrl.planner.timing import Stopwatch
from jaxhrl.runs import config as run_config
from jaxhrl.runs.checkpoint import Checkpointer
from jaxhrl.runs.scaffold import Run
from jaxhrl.skills.frozen import SKILL_OF_CHOICE, load_skills
from jaxhrl.teachers.base import make_teacher
from jaxhrl.teachers.bot import bot_choice

AUDIT_BUCKETS = 1000  # a state is audited when its key falls in the first share of this many buckets


class _Teaching:
    """The teacher's side of the loop: rate-limited offers, label merging, the bounded-lag
    waits, its log figures."""

    def __init__(self, teacher, cfg: PlannerTrainConfig):
        self.teacher, self.cfg = teacher, cfg
        self.keys = np.zeros(cfg.num_envs, np.int64)  # teacher key of each env's option start
        self.last_query = np.full(cfg.num_envs, -(10**9), np.int64)  # env frame of its last query
        self.blocked_s = 0.0  # time spent inside non-blocking teacher calls (should stay ~0)
        self.sampled = self.labelled = 0
        self.decisions: list[int] = []  # keys of the option starts since the last log line
        self.bounded = cfg.label_lag_frames >= 0 or cfg.label_lag_s >= 0
        self.waiting: dict[int, tuple[int, int, float]] = {}  # env -> (key, env frame, time) of its open query
        self.wait_s, self.waits = 0.0, 0
        self.silenced = False  # queries stopped for good (the teacher annealed away)
        # The oracle's choice of an audited share of the queried states (for the logs only).
        self.audit_below = int(cfg.audit_fraction * AUDIT_BUCKETS)
        self.oracle: dict[int, int] = {}

    def offer(self, runner: OptionRunner, idx, env_frames: np.ndarray, querying: bool = True) -> None:
        """``querying`` False: states are still keyed (for the label fraction) but none is sent,
        and the queries still queued are dropped."""
        if self.teacher is None:
            return
        if not querying and not self.silenced:
            self.silenced = True
            cancel = getattr(self.teacher, "cancel_queued", None)  # the bot answers at once: nothing queued
            if cancel is not None:
                cancel()
        t = time.perf_counter()
        for i in idx:
            query = querying and env_frames[i] - self.last_query[i] >= self.cfg.query_interval
            self.keys[i] = key = self.teacher.observe(runner.vec.envs[i], query)
            self.decisions.append(key)
            if query and key % AUDIT_BUCKETS < self.audit_below and key not in self.oracle:
                choice = bot_choice(runner.vec.envs[i])
                self.oracle[key] = -1 if choice is None else choice
            if query:
                self.last_query[i] = env_frames[i]
                if self.bounded:
                    self.waiting[i] = (key, env_frames[i], t)
        self.blocked_s += time.perf_counter() - t

    def bound_lag(self, env_frames: np.ndarray) -> None:
        """Bounded-lag mode: wait for each queried label that is older than the bound, in
        frames of its env or in seconds. Off by default (the loop never waits)."""
        if not self.waiting:
            return
        wait = getattr(self.teacher, "wait", None)  # teachers that answer at once have nothing to wait for
        now = time.perf_counter()
        cfg = self.cfg
        for i, (key, frame, since) in list(self.waiting.items()):
            if wait is None or wait(key, 0):
                del self.waiting[i]
            elif ((cfg.label_lag_frames >= 0 and env_frames[i] - frame >= cfg.label_lag_frames)
                  or (cfg.label_lag_s >= 0 and now - since >= cfg.label_lag_s)):
                t = time.perf_counter()
                # A request is bounded by its timeout and retries, so this wait ends.
                wait(key, (cfg.llm.retries + 1) * (cfg.llm.timeout + cfg.llm.max_delay))
                self.wait_s += time.perf_counter() - t
                self.waits += 1
                del self.waiting[i]

    def labels(self, keys: np.ndarray):
        """(label, has label, the oracle's audited choice or -1) per key."""
        oracle = np.array([self.oracle.get(int(k), -1) for k in keys], np.int32) if self.oracle else \
            np.full(len(keys), -1, np.int32)
        if self.teacher is None:
            return np.zeros(len(keys), np.int32), np.zeros(len(keys), bool), oracle
        t = time.perf_counter()
        labels, has = self.teacher.lookup(keys)
        self.blocked_s += time.perf_counter() - t
        self.sampled += len(keys)
        self.labelled += int(has.sum())
        return labels, has, oracle

    def pop_stats(self) -> dict:
        if self.teacher is None:
            return {}
        out = dict(self.teacher.stats())
        out["teacher/label_fraction"] = self.labelled / max(1, self.sampled)
        _, has = self.teacher.lookup(np.array(self.decisions, np.int64))
        out["teacher/decision_label_fraction"] = float(has.mean()) if len(has) else 0.0
        out["teacher/decisions"] = float(len(self.decisions))
        out["teacher/blocked_s"] = self.blocked_s
        out["teacher/wait_s"], out["teacher/waits"] = self.wait_s, float(self.waits)
        self.sampled = self.labelled = 0
        self.decisions = []
        return out


def teacher_scale(cfg: PlannerTrainConfig, frames: int) -> float:
    """The annealed fraction of the teacher's influence: 1, or 1 -> 0 over --bonus-anneal-frames."""
    if cfg.bonus_anneal_frames <= 0:
        return 1.0
    return max(0.0, 1.0 - frames / cfg.bonus_anneal_frames)


def bonus_scale(cfg: PlannerTrainConfig, frames: int) -> float:
    return cfg.bonus * teacher_scale(cfg, frames)


def margin_scale(cfg: PlannerTrainConfig, frames: int) -> float:
    return teacher_scale(cfg, frames) if cfg.anneal_margin else 1.0


def teacher_heard(cfg: PlannerTrainConfig, frames: int) -> bool:
    """Whether labels still change the updates (or the advisor, which learns them throughout).
    Once the bonus and the margin loss are both annealed to 0 no new query is sent: an embedded
    LLM would otherwise hold a core to the end."""
    return (bonus_scale(cfg, frames) > 0 or margin_scale(cfg, frames) * cfg.dqn.margin_weight > 0
            or cfg.explore_advice > 0)


def train(cfg: PlannerTrainConfig) -> dict:
    """Train until ``cfg.frames``; returns the last metrics line."""
    run_dir = pathlib.Path(cfg.run_dir)
    skills = load_skills(cfg.skills_dir, cfg.skill_temperature)
    learner = Learner(cfg)
    q_values, advisor = learner.q_values, learner.advisor
    run = Run(cfg, desc=f"planner {cfg.teacher} {cfg.env}", sidecar="replay")
    fresh = {"frames": 0, "options": 0, "grad_steps": 0, "episodes": None, "rng": None, "heads": None}
    replay = ReplayBuffer(cfg.dqn.buffer_size, grid_shape(cfg.env))

    def load_replay(path, saved):
        replay.load(path)
        if "replay_size" in saved and (replay.size, replay.cursor) != (saved["replay_size"], saved["replay_cursor"]):
            raise ValueError(f"{path} holds {replay.size} options, its checkpoint {saved['replay_size']}")

    saved, host, _ = run.start(learner.to_save(), fresh, load_replay)
    learner.restore(saved)
    nstep = NStep(cfg.dqn.n_step)
    rng = np.random.default_rng(cfg.seed)
    if host["rng"]:
        rng.bit_generator.state = host["rng"]
    frames, options, grad_steps = host["frames"], host["options"], host["grad_steps"]

    vec = VecEnv(cfg.env, cfg.num_envs, lambda i, e: envs.train_seed(cfg.seed, i, e), skills.view,
                 episodes=host["episodes"], keep_final_grids=True, obs=skills.obs)
    clock = Stopwatch()
    runner = OptionRunner(vec, skills, skills.params, cfg.max_option_frames, cfg.gamma,
                          jax.random.fold_in(jax.random.key(cfg.seed + 1), frames), mask_achieved=cfg.mask_achieved,
                          stopwatch=clock)
    teaching = _Teaching(make_teacher(cfg.teacher, cfg.llm, run_dir, bot_accuracy=cfg.bot_accuracy,
                                      seed=cfg.seed), cfg)
    selector = HeadSelector(cfg.num_envs, cfg.seed) if cfg.advice == "select" else None
    if selector is not None:
        selector.restore(host.get("heads"))
    env_frames = np.zeros(cfg.num_envs, np.int64)
    window = {"returns": [], "successes": [], "option_frames": [], "achieved": [], "losses": []}
    last, t_log, frames_log = {}, time.perf_counter(), frames
    next_log = (frames // cfg.log_interval + 1) * cfg.log_interval
    # Gradient steps run in a worker thread while the envs step (XLA releases the GIL, so both
    # cores work). Deterministic: batches are sampled in this thread, and the updates submitted
    # after one frame's decisions finish before the next frame's decisions, which therefore use
    # parameters that are exactly one frame behind the transitions (DQN is off-policy anyway).
    worker = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="dqn-update")
    work, credit = [], 0.0
    _compile_batch_sizes(runner, q_values, learner.state.params, cfg.mask_absent)
    try:
        while frames < cfg.frames:
            eps = dqn.epsilon(cfg.dqn, frames, cfg.frames)
            idx = runner.pending()
            if len(idx):
                with clock.part("planner_act"):
                    greedy = _greedy(runner, idx, q_values, learner, selector, cfg.mask_absent)
                    choices = _choose(runner, idx, q_values, learner.state.params, eps, rng, cfg.mask_absent,
                                      advisor, greedy)
                runner.set_choices(idx, choices)
                with clock.part("teacher"):
                    teaching.offer(runner, idx, env_frames, teacher_heard(cfg, frames))
            with clock.part("teacher"):
                teaching.bound_lag(env_frames)
            future = worker.submit(learner.apply, work) if work else None
            ends = runner.step()
            if future is not None:
                with clock.part("update_wait"):
                    window["losses"] += future.result()
                work = []
            frames += cfg.num_envs
            env_frames += 1
            run.bar.update(cfg.num_envs)
            for end in ends:
                options += 1
                window["option_frames"].append(end.frames)
                window["achieved"].append(end.achieved)
                if end.terminated or end.truncated:
                    window["returns"].append(end.episode_return)
                    window["successes"].append(end.success)
                    if selector is not None:
                        selector.episode_ended(end.env, end.success)
                with clock.part("replay"):
                    for transition, key in nstep.add(end, teaching.keys[end.env]):
                        replay.add(transition, key)
                if replay.size < cfg.dqn.warmup:
                    continue
                credit += cfg.dqn.updates_per_option
                while credit >= 1.0:
                    credit -= 1.0
                    with clock.part("replay"):
                        batch, keys = replay.sample(rng, cfg.dqn.batch_size)
                    scales = bonus_scale(cfg, frames), margin_scale(cfg, frames)
                    with clock.part("teacher"):
                        labels = teaching.labels(keys)
                    work.append((batch, *labels, *scales))
                    grad_steps += 1
            if frames < next_log and frames < cfg.frames:
                continue
            fps = (frames - frames_log) / (time.perf_counter() - t_log)
            timing = clock.pop()
            t_eval = time.perf_counter()
            acting = learner.state if selector is None or selector.best() == 0 else learner.critic
            ev = evaluate_planner(greedy_dqn(q_values, acting.params, cfg.mask_absent), cfg.env, cfg.eval_episodes,
                                  skills, cfg.max_option_frames, cfg.gamma, mask_achieved=cfg.mask_achieved)
            last = _log_line(frames, fps, eps, options, grad_steps, replay.size, window, ev)
            last.update(timing, **{"time/eval_s": round(time.perf_counter() - t_eval, 3)})
            last["planner/bonus_scale"] = bonus_scale(cfg, frames)
            last["planner/margin_scale"] = margin_scale(cfg, frames)
            last.update(teaching.pop_stats())
            if cfg.advice == "q-filter":
                last.update(qfilter.pass_rates(last))
            if selector is not None:
                last.update(selector.pop_stats())
            run.commit(learner.to_save(), {"frames": frames, "options": options, "grad_steps": grad_steps,
                               "episodes": vec.episodes.tolist(), "rng": rng.bit_generator.state,
                               "replay_size": replay.size, "replay_cursor": replay.cursor,
                               "heads": None if selector is None else selector.state()}, last, replay.save)
            run.bar.set_postfix(success=f"{ev['success_rate']:.2f}", ret=f"{ev['return_mean']:.3f}")
            window = {k: [] for k in window}
            next_log += cfg.log_interval
            t_log, frames_log = time.perf_counter(), frames
    finally:
        worker.shutdown()
        run.close()
        if teaching.teacher is not None:
            teaching.teacher.close()
    return last or run.last_line()  # nothing done: a resumed, finished run reports its last line


def _compile_batch_sizes(runner, q_values, params, mask_absent) -> None:
    """Compile the skills' forward pass and the Q network for every batch size the loop will use
    before it starts (one env group or decision batch of each padded size), so that no compile
    lands inside a log interval's timing. Nothing is stepped and no random state is used."""
    n = runner.vec.num_envs
    sizes = [1 << k for k in range(n.bit_length()) if 1 << k <= n]
    skills, image, key = runner.skills, runner.skill_obs.image, jax.random.key(0)
    for skill in range(len(grammar.SKILLS)):
        choice = int(np.flatnonzero(SKILL_OF_CHOICE == skill)[0])
        for size in sizes:
            skills.act(runner.skill_params, skills.initial_carry(size), image[:size], np.full(size, choice, np.int32),
                       np.ones(size, bool), key, runner.greedy)
    for size in sizes:
        greedy_choices(runner, q_values, params, mask_absent, np.arange(size))


def _greedy(runner, idx, q_values, learner, selector, mask_absent):
    """(greedy choices, valid choices) of the envs ``idx``: the DQN's, or with a head selector
    each env's acting network's."""
    if selector is None:
        return greedy_choices(runner, q_values, learner.state.params, mask_absent, idx)
    choices = np.zeros(len(idx), np.int64)
    valid = np.zeros((len(idx), grammar.NUM_CHOICES), bool)
    for head, state in enumerate((learner.state, learner.critic)):
        rows = np.flatnonzero(selector.head[idx] == head)
        if len(rows):
            choices[rows], valid[rows] = greedy_choices(runner, q_values, state.params, mask_absent, idx[rows])
    return choices, valid


def _choose(runner, idx, q_values, params, eps, rng, mask_absent, advisor=None, greedy=None):
    """Epsilon-greedy choices for the envs ``idx``; with an advisor, an exploratory choice is
    its draw with probability ``advisor.share``, else uniform over the valid choices.
    ``greedy``: the envs' (greedy choices, valid choices), if already computed."""
    choices, valid = greedy_choices(runner, q_values, params, mask_absent, idx) if greedy is None else greedy
    explored = np.flatnonzero(rng.random(len(idx)) < eps)
    if advisor is not None and len(explored):
        advised = explored[rng.random(len(explored)) < advisor.share]
        if len(advised):
            choices[advised] = advisor.explore(decision_inputs(runner, mask_absent), idx[advised], rng)
        explored = np.setdiff1d(explored, advised)
    for k in explored:
        choices[k] = rng.choice(np.flatnonzero(valid[k]))
    return choices.astype(np.int32)


def _log_line(frames, fps, eps, options, grad_steps, replay_size, window, ev) -> dict:
    mean = lambda xs: float(np.mean(xs)) if len(xs) else None  # noqa: E731
    line = {"frames": frames, "fps": round(fps, 1), "planner/epsilon": eps, "planner/options": options,
            "planner/grad_steps": grad_steps, "planner/replay_size": replay_size,
            "planner/option_frames_mean": mean(window["option_frames"]),
            "planner/subgoal_rate": mean(window["achieved"]),
            "train/return_mean": mean(window["returns"]), "train/success_rate": mean(window["successes"]),
            "train/episodes": len(window["returns"])}
    if window["losses"]:
        losses = jax.device_get(window["losses"])
        line.update({f"loss/{k}": float(np.mean([m[k] for m in losses])) for k in losses[0]})
    for k, v in ev.items():  # per-skill figures flattened, so TensorBoard gets one scalar each
        flat = {f"eval/{k}/{skill}": x for skill, x in v.items()} if isinstance(v, dict) else {f"eval/{k}": v}
        line.update(flat)
    return line


def load_planner(run_dir):
    """(config, params, q_values) of a planner run's latest checkpoint (no optimiser is built)."""
    cfg = run_config.load(PlannerTrainConfig, run_dir)
    net = PlannerNet(cfg.net)
    checkpointer = Checkpointer(pathlib.Path(run_dir) / "checkpoints")
    params = checkpointer.restore_params()
    checkpointer.close()
    return cfg, params, dqn.make_q_values(net)
