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
from jaxhrl.planner import dqn, prior, qfilter
from jaxhrl.planner.config import SELECT_ADVICE, TIEBREAK_ADVICE, PlannerTrainConfig
from jaxhrl.planner.evaluation import decision_inputs, decision_rows, evaluate_planner, greedy_choices, greedy_dqn
from jaxhrl.planner.heads import HeadSelector
from jaxhrl.planner.learner import Learner, grid_shape, planner_net, tiebreak_rule
from jaxhrl.planner.options import OptionRunner
from jaxhrl.planner.replay import NStep, ReplayBuffer
from jaxhrl.planner.teaching import Teaching, bonus_scale, margin_scale, teacher_heard, tiebreak_delta
from jaxhrl.planner.timing import Stopwatch
from jaxhrl.runs import config as run_config
from jaxhrl.runs.checkpoint import Checkpointer
from jaxhrl.runs.scaffold import Run
from jaxhrl.skills.frozen import SKILL_OF_CHOICE, load_skills
from jaxhrl.teachers.factory import make_teacher

def train(cfg: PlannerTrainConfig) -> dict:
    """Train until ``cfg.frames``; returns the last metrics line."""
    run_dir = pathlib.Path(cfg.run_dir)
    skills = load_skills(cfg.skills_dir, cfg.skill_temperature)
    learner = Learner(cfg)
    q_values, advisor = learner.q_values, learner.advisor
    run = Run(cfg, desc=f"planner {cfg.teacher} {cfg.env}", sidecar="replay")
    fresh = {"frames": 0, "options": 0, "grad_steps": 0, "episodes": None, "rng": None, "heads": None,
             "budget": None}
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
    budget = q_values if hasattr(q_values, "greedy") else None  # --tiebreak-budget: per env and episode
    if budget is not None:
        budget.restore(runner, host.get("budget"))
    teaching = Teaching(make_teacher(cfg.teacher, cfg.llm, run_dir, bot_accuracy=cfg.bot_accuracy,
                                      seed=cfg.seed), cfg)
    selector = head_selector(cfg) if cfg.advice in SELECT_ADVICE else None
    # tiebreak-select's heads differ in how fast they succeed as much as in whether: scored by return
    score = "episode_return" if cfg.advice == "tiebreak-select" else "success"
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
    _compile_batch_sizes(runner, learner.heads(), cfg.mask_absent, learner.head_choices, learner.state.params)
    try:
        while frames < cfg.frames:
            eps = dqn.epsilon(cfg.dqn, frames, cfg.frames)
            if cfg.advice in TIEBREAK_ADVICE:
                learner.delta = tiebreak_delta(cfg, frames)
            idx = runner.pending()
            if len(idx):
                with clock.part("planner_act"):
                    greedy = _greedy(runner, idx, learner, selector, cfg.mask_absent)
                    probing = selector is not None and selector.probes  # --probe-envs: those envs play greedily
                    explore = np.where(idx < selector.probes, 0.0, eps) if probing else eps
                    choices = _choose(runner, idx, q_values, learner.state.params, explore, rng, cfg.mask_absent,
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
                        selector.episode_ended(end.env, getattr(end, score))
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
            budget_stats = {} if budget is None else budget.pop_stats()  # this interval's training decisions
            t_eval = time.perf_counter()
            acting = learner.heads()[0 if selector is None else selector.best()]
            ev = evaluate_planner(greedy_dqn(*acting, cfg.mask_absent), cfg.env, cfg.eval_episodes,
                                  skills, cfg.max_option_frames, cfg.gamma, mask_achieved=cfg.mask_achieved)
            if budget is not None:
                budget.pop_stats()  # the evaluation's decisions, dropped: the figures are training's
            last = _log_line(frames, fps, eps, options, grad_steps, replay.size, window, ev)
            last.update(timing, **{"time/eval_s": round(time.perf_counter() - t_eval, 3)})
            last["planner/bonus_scale"] = bonus_scale(cfg, frames)
            last["planner/margin_scale"] = margin_scale(cfg, frames)
            last.update(teaching.pop_stats())
            if cfg.advice == "q-filter":
                last.update(qfilter.pass_rates(last))
            if selector is not None:
                last.update(selector.pop_stats())
            last.update(budget_stats)
            run.commit(learner.to_save(), {"frames": frames, "options": options, "grad_steps": grad_steps,
                               "episodes": vec.episodes.tolist(), "rng": rng.bit_generator.state,
                               "replay_size": replay.size, "replay_cursor": replay.cursor,
                               "heads": None if selector is None else selector.state(),
                               "budget": None if budget is None else budget.state(runner)}, last, replay.save)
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


def _compile_batch_sizes(runner, heads, mask_absent, head_choices=None, choices_params=None) -> None:
    """Compile the skills' forward pass, each acting head's Q function and the heads' choices in
    one pass (`Learner.head_choices`, with ``choices_params``) for every batch size the loop will use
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
    for values, params in heads:
        for size in sizes:
            if hasattr(values, "greedy"):  # a budget's rule: compiled without spending the envs' budgets
                values.compile(params, *decision_inputs(runner, mask_absent, decision_rows(np.arange(size))))
            else:
                greedy_choices(runner, values, params, mask_absent, np.arange(size))
    for size in sizes if head_choices is not None else ():  # the heads' training choices in one pass
        head_choices(choices_params, *decision_inputs(runner, mask_absent, decision_rows(np.arange(size))))


def head_selector(cfg: PlannerTrainConfig) -> HeadSelector:
    """The head selector of the --advice modes that select (`heads`), as the run configures it."""
    return HeadSelector(cfg.num_envs, cfg.seed, aligned=cfg.advice == "tiebreak-select",
                        heads=3 if cfg.select_imitation else 2, playing=None if cfg.imitation_plays else 2,
                        probes=cfg.probe_envs)


def _greedy(runner, idx, learner, selector, mask_absent):
    """(greedy choices, valid choices) of the envs ``idx``: the DQN's, or with a head selector
    each env's acting head's (`Learner.heads`)."""
    heads = learner.heads()
    if selector is None:
        return greedy_choices(runner, *heads[0], mask_absent, idx)
    if learner.head_choices is not None:  # every head's choice from one pass, each env's taken
        grid, tokens, mask, valid = decision_inputs(runner, mask_absent, decision_rows(idx))
        choices = np.asarray(learner.head_choices(learner.state.params, grid, tokens, mask, valid))
        return choices[selector.head[idx], np.arange(len(idx))], valid[:len(idx)]
    choices = np.zeros(len(idx), np.int64)
    valid = np.zeros((len(idx), grammar.NUM_CHOICES), bool)
    for head, (values, params) in enumerate(heads):
        rows = np.flatnonzero(selector.head[idx] == head)
        if len(rows):
            choices[rows], valid[rows] = greedy_choices(runner, values, params, mask_absent, idx[rows])
    return choices, valid


def _choose(runner, idx, q_values, params, eps, rng, mask_absent, advisor=None, greedy=None):
    """Epsilon-greedy choices for the envs ``idx`` (``eps``: one, or one per env); with an
    advisor, an exploratory choice is its draw with probability ``advisor.share``, else uniform
    over the valid choices.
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
    """(config, params, Q function) of a planner run's latest checkpoint (no optimiser is built):
    with a head selector (--advice select, prior-select, tiebreak-select) the head its saved windows rate best,
    as the run's own evaluations used; with tiebreak its choice rule (`learner.tiebreak_rule`)
    with the delta of the checkpoint's frames."""
    cfg = run_config.load(PlannerTrainConfig, run_dir)
    net = planner_net(cfg)
    checkpointer = Checkpointer(pathlib.Path(run_dir) / "checkpoints")
    try:
        params, step = checkpointer.restore_params_and_step()
        frames = checkpointer.restore_host(step).get("frames", cfg.frames)
        head = 0
        if cfg.advice in SELECT_ADVICE:
            selector = head_selector(cfg)
            selector.restore(checkpointer.restore_host(step).get("heads"))
            head = selector.best()
        if cfg.advice == "select" and head == 1:  # the critic: the companion after the advisor, if any
            params, _ = checkpointer.restore_params_and_step(step, companion=int(cfg.explore_advice > 0))
    finally:
        checkpointer.close()
    if cfg.advice == "prior-select" and head == 0:
        return cfg, params, prior.make_imitation_values(net)
    if cfg.advice == "tiebreak-select" and head == 1:
        return cfg, params, dqn.make_q_values(net)
    if cfg.advice == "tiebreak-select" and head == 2:  # --select-imitation's: the prior's own choice
        return cfg, params, prior.make_imitation_values(net)
    if cfg.advice in TIEBREAK_ADVICE:
        return cfg, params, tiebreak_rule(net, cfg, tiebreak_delta(cfg, frames))
    return cfg, params, dqn.make_q_values(net)
