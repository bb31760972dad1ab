"""The planner's parts: bot oracle, options (SMDP transitions), replay/n-step, Q-network, DQN update."""

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from support import oracle_choices_along_bot_play
from minigrid.utils.baby_ai_bot import BabyAIBot

from jaxhrl.env import envs, grammar
from jaxhrl.env.vecenv import VecEnv
from jaxhrl.nets.planner import PlannerNet, PlannerNetConfig
from jaxhrl.planner import dqn
from jaxhrl.planner.config import PlannerTrainConfig
from jaxhrl.planner.options import OptionRunner, present_choices
from jaxhrl.planner.replay import NStep, ReplayBuffer
from jaxhrl.planner.teaching import bonus_scale, margin_scale, teacher_heard
from jaxhrl.planner.transitions import OptionEnd, PlannerObs
from jaxhrl.skills.frozen import load_skills
from jaxhrl.teachers import bot as bot_oracle

TINY_PLANNER = PlannerNetConfig(embed=8, cell=8, goal=16, word_embed=8, hidden=32)


@pytest.fixture(scope="module")
def skills():
    return load_skills()


def _bot_episode_choices(env_id, seed, steps=400):
    """Distinct consecutive oracle choices along the bot's own trajectory."""
    env = envs.make_env(env_id)
    envs.quiet_reset(env, seed)
    return (env, *oracle_choices_along_bot_play(env, steps))


def test_bot_oracle_plans_key_unlock_then_goal_in_gotoimpunlock():
    env, seen, reward = _bot_episode_choices("BabyAI-GoToImpUnlock-v0", envs.eval_seed(1))
    texts = [grammar.CHOICES[c].text for c in seen]
    assert reward > 0
    door = texts[1].split()[2]
    assert texts == [f"pick up the {door} key", f"unlock the {door} door", grammar.normalise(env.mission)
                     .replace("go to a ", "go to the ")]


@pytest.mark.parametrize("env_id", ["BabyAI-GoToObj-v0", "BabyAI-Pickup-v0", "BabyAI-OpenDoor-v0"])
def test_bot_oracle_answers_the_mission_on_other_levels(env_id):
    env = envs.make_env(env_id)
    envs.quiet_reset(env, envs.eval_seed(0))
    choice = bot_oracle.bot_choice(env)
    assert choice is not None
    words = set(grammar.normalise(env.mission).split())
    c = grammar.CHOICES[choice]
    assert c.color in words or c.type == "door"  # the mission's object, or a door on the way


def test_bot_oracle_guard_stops_a_looping_bot(monkeypatch):
    env = envs.make_env("BabyAI-GoToImpUnlock-v0")
    envs.quiet_reset(env, 3)

    def forever(self, action_taken=None):
        while True:
            pass

    monkeypatch.setattr(BabyAIBot, "replan", forever)
    t = time.perf_counter()
    assert bot_oracle.bot_choice(env, time_limit_s=0.2) is None
    assert time.perf_counter() - t < 2.0
    closed = [c for c in env.grid.grid if c is not None and c.type == "door" and not c.is_locked]
    assert not any(c.is_open for c in closed)  # doors opened for planning are closed again


def test_bot_teacher_labels_by_state_key():
    teacher = bot_oracle.BotTeacher()
    env = envs.make_env("BabyAI-GoToImpUnlock-v0")
    envs.quiet_reset(env, envs.eval_seed(1))
    key = teacher.observe(env, query=True)
    other = envs.make_env("BabyAI-GoToImpUnlock-v0")
    envs.quiet_reset(other, envs.eval_seed(2))
    unseen = teacher.observe(other, query=False)
    labels, has = teacher.lookup(np.array([key, unseen, key]))
    assert has.tolist() == [True, False, True]
    assert labels[0] == bot_oracle.bot_choice(env) and labels[1] == -1
    assert teacher.observe(env) == key and teacher.stats()["teacher/hits"] == 1


def test_present_choices_follow_the_grid():
    env = envs.make_env("BabyAI-GoToImpUnlock-v0")
    envs.quiet_reset(env, 5)
    valid = present_choices(envs.full_grid(env))
    for i, c in enumerate(grammar.CHOICES):
        kinds = {(o.type, o.color) for o in env.grid.grid if o is not None}
        assert valid[i] == ((c.type, c.color) in kinds), c


def test_achieved_subgoals_can_be_masked_but_never_every_choice():
    from minigrid.core.world_object import Ball

    from jaxhrl.env import verifiers
    from jaxhrl.planner.options import unachieved_choices

    env = envs.make_env("BabyAI-GoToImpUnlock-v0")
    envs.quiet_reset(env, 5)
    env.unwrapped.grid.set(*env.unwrapped.front_pos, Ball("purple"))  # now facing a purple ball
    valid = present_choices(envs.full_grid(env))
    masked = unachieved_choices(env, valid)
    goto_ball = next(i for i, c in enumerate(grammar.CHOICES) if c.text == "go to the purple ball")
    assert valid[goto_ball] and not masked[goto_ball]
    assert all(masked[i] == (valid[i] and not verifiers.achieved(env, i)) for i in range(grammar.NUM_CHOICES))
    only = np.zeros_like(valid)
    only[goto_ball] = True
    assert (unachieved_choices(env, only) == only).all()  # a planner always keeps a choice


def test_options_give_smdp_transitions(skills):
    gamma, n = 0.9, 4
    vec = VecEnv("BabyAI-GoToObj-v0", n, lambda i, e: envs.train_seed(0, i, e), skills.view,
                 keep_final_grids=True, obs=skills.obs)
    for env in vec.envs:  # short episodes (BabyAI sets max_steps at every reset): time limits are
        def short_reset(*args, _reset=env.reset, _env=env, **kwargs):  # certain however good the skills
            out = _reset(*args, **kwargs)
            _env.unwrapped.max_steps = 12
            return out
        env.reset = short_reset
    runner = OptionRunner(vec, skills, skills.params, max_option_frames=5, gamma=gamma, key=jax.random.key(0))
    rng = np.random.default_rng(0)
    ends, steps = [], 0
    while steps < 300:
        idx = runner.pending()
        runner.set_choices(idx, rng.integers(0, 18, len(idx)))
        ends += runner.step()
        steps += 1
    assert all(1 <= e.frames <= 5 for e in ends)
    assert all(e.frames == 5 or e.achieved or e.terminated or e.truncated for e in ends)  # why each ended
    assert all(abs(e.discount - gamma ** e.frames) < 1e-9 for e in ends)
    in_flight = runner.frames[runner.choice >= 0].sum()  # frames of options still running
    assert sum(e.frames for e in ends) + in_flight == steps * n  # every frame belongs to one option
    episode_ends = [e for e in ends if e.terminated or e.truncated]
    assert episode_ends and all(e.obs.grid.shape == (8, 8, 6) for e in ends)
    for e in ends:  # rewards only where an episode ended in success, discounted within the option
        if e.success:
            assert 0 < e.reward <= gamma ** (e.frames - 1) + 1e-6
        else:
            assert e.reward == 0.0
    truncated = [e for e in ends if e.truncated]
    assert truncated and all(e.next_obs.grid[..., 3].any() for e in truncated)  # the final state, agent on it


def _end(env, reward, discount, terminated=False, truncated=False, frames=3):
    obs = PlannerObs(np.full((2, 2, 6), frames, np.uint8), np.zeros(4, np.int32), np.zeros(4, bool),
                     np.ones(48, bool))
    return OptionEnd(env, obs, 1, reward, discount, obs, terminated, truncated, frames, False, 0.0, False)


@pytest.mark.slow
def test_the_bot_planner_agrees_with_the_oracle_and_a_fixed_planner_mostly_does_not(skills):
    from jaxhrl.planner.evaluation import bot_planner, evaluate_planner

    env_id = "BabyAI-GoToLocal-v0"
    bot = evaluate_planner(bot_planner(), env_id, 4, skills, 64, 0.99, oracle_agreement=True)
    assert bot["oracle_agreement"] == 1.0 and bot["oracle_skill_agreement"] == 1.0
    unlock_red = grammar.index("unlock", "red", "door")  # never what GoToLocal asks for
    fixed = evaluate_planner(lambda runner, idx: np.full(len(idx), unlock_red), env_id, 2, skills, 8, 0.99,
                             oracle_agreement=True)
    assert fixed["oracle_agreement"] == 0.0 and fixed["oracle_skill_agreement"] == 0.0
    # per skill: the oracle's options are goto/pickup/open ones here; the fixed planner's all unlock
    # (GoToLocal has no door: only an option that happens to end the episode in success counts)
    assert set(bot["subgoal_rate_by_skill"]) <= {"goto", "open", "pickup"}
    assert all(0.0 <= r <= 1.0 for r in bot["subgoal_rate_by_skill"].values())
    assert sum(bot["options_by_skill"].values()) == pytest.approx(bot["options_mean"])
    assert set(fixed["subgoal_rate_by_skill"]) == {"unlock"}
    assert fixed["options_by_skill"]["unlock"] == pytest.approx(fixed["options_mean"])


def test_nstep_combines_options_and_flushes_at_episode_end():
    nstep = NStep(2)
    assert nstep.add(_end(0, 1.0, 0.5)) == []
    (t, extra), = nstep.add(_end(0, 2.0, 0.25), extra=7)
    assert t.reward == 1.0 + 0.5 * 2.0 and t.discount == 0.5 * 0.25 and t.frames == 6 and extra is None
    out = nstep.add(_end(0, 4.0, 0.5, terminated=True))
    assert [round(x.reward, 6) for x, _ in out] == [2.0 + 0.25 * 4.0, 4.0]
    assert all(x.terminated for x, _ in out) and nstep.pending[0] == []


def test_replay_ring_and_terminal_discount(tmp_path):
    buffer = ReplayBuffer(3, (2, 2, 6), mission_len=4)
    for k in range(5):
        buffer.add(_end(0, float(k), 0.9, terminated=(k == 4)), key=k)
    assert buffer.size == 3 and sorted(buffer.data["key"].tolist()) == [2, 3, 4]
    assert buffer.data["discount"][buffer.data["key"] == 4][0] == 0.0
    batch, keys = buffer.sample(np.random.default_rng(0), 8)
    assert batch.grid.shape == (8, 2, 2, 6) and set(keys.tolist()) <= {2, 3, 4}
    buffer.save(tmp_path / "r.npz")
    other = ReplayBuffer(3, (2, 2, 6), mission_len=4)
    other.load(tmp_path / "r.npz")
    assert other.size == 3 and all(np.array_equal(other.data[k], buffer.data[k]) for k in buffer.data)


def test_match_matrix():
    m = dqn.match_matrix()
    red_ball_goto, red_ball_pickup = grammar.index("goto", "red", "ball"), grammar.index("pickup", "red", "ball")
    assert m[red_ball_goto, red_ball_goto] == 1.0
    assert m[red_ball_goto, red_ball_pickup] == pytest.approx(2 / 3)
    assert m[grammar.index("open", "red", "door"), grammar.index("unlock", "blue", "door")] == pytest.approx(1 / 3)


@pytest.mark.parametrize("size", [(8, 8), (22, 22), (13, 7)])
def test_planner_net_takes_any_grid_size(size):
    net = PlannerNet(PlannerNetConfig(embed=8, cell=8, conv=(4,), goal=16, word_embed=8, hidden=32))
    state = dqn.init_dqn_state(net, dqn.DQNConfig(), (*size, 6), jax.random.key(0))
    q = jax.jit(net.apply)(state.params, jnp.zeros((3, *size, 6), jnp.uint8), jnp.ones((3, 5), jnp.int32),
                           jnp.ones((3, 5), bool))
    assert q.shape == (3, 48)


def test_grounded_head_reads_the_cells_a_choice_names():
    from minigrid.core.constants import COLOR_TO_IDX, OBJECT_TO_IDX

    from jaxhrl.nets.planner import GroundedHead

    grid = np.zeros((1, 9, 7, 6), np.uint8)
    grid[..., 0] = OBJECT_TO_IDX["empty"]
    grid[0, 4, 3, :2] = OBJECT_TO_IDX["ball"], COLOR_TO_IDX["red"]
    grid[0, 2, 5, :2] = OBJECT_TO_IDX["door"], COLOR_TO_IDX["blue"]
    rng = np.random.default_rng(0)
    x, features = rng.normal(size=(1, 9, 7, 8)).astype(np.float32), rng.normal(size=(1, 16)).astype(np.float32)
    head = GroundedHead(16)
    params = head.init(jax.random.key(0), x, features, grid)
    apply = jax.jit(head.apply)
    q = np.asarray(apply(params, x, features, grid))
    assert q.shape == (1, 48)
    moved = x.copy()
    moved[0, 4, 3] += 1.0  # new features on the red ball's cell only
    changed = set(np.flatnonzero(~np.isclose(np.asarray(apply(params, moved, features, grid))[0], q[0])))
    assert changed == {grammar.index("goto", "red", "ball"), grammar.index("pickup", "red", "ball")}
    moved = x.copy()
    moved[0, 2, 5] += 1.0  # the blue door's cell: its open and unlock choices
    changed = set(np.flatnonzero(~np.isclose(np.asarray(apply(params, moved, features, grid))[0], q[0])))
    assert changed == {grammar.index("open", "blue", "door"), grammar.index("unlock", "blue", "door")}
    carrying = grid.copy()
    carrying[0, 1, 1, 4:6] = OBJECT_TO_IDX["key"], COLOR_TO_IDX["blue"]  # the agent carries the blue key
    changed = set(np.flatnonzero(~np.isclose(np.asarray(apply(params, x, features, carrying))[0], q[0])))
    # Carrying it (goto and pick up the blue key), a key of its colour (every blue choice).
    assert changed == {i for i, c in enumerate(grammar.CHOICES) if c.color == "blue"}


@pytest.mark.parametrize("head", ["flat", "grounded"])
def test_planner_net_heads_give_48_values(head):
    net = PlannerNet(PlannerNetConfig(embed=8, cell=8, goal=16, word_embed=8, hidden=32, head=head, grounded=16))
    state = dqn.init_dqn_state(net, dqn.DQNConfig(), (9, 7, 6), jax.random.key(0))
    q = jax.jit(net.apply)(state.params, jnp.zeros((3, 9, 7, 6), jnp.uint8), jnp.ones((3, 5), jnp.int32),
                           jnp.ones((3, 5), bool))
    assert q.shape == (3, 48) and bool(jnp.isfinite(q).all())


def test_margin_loss_asks_the_label_to_beat_every_other_valid_choice():
    q = jnp.array([[1.0, 0.5, 2.0], [1.0, 0.95, 0.0], [0.0, 0.0, 5.0]])
    valid = jnp.array([[True, True, False], [True, True, True], [True, True, True]])
    label = jnp.array([0, 0, 1])
    # Row 0: choice 2 is invalid, so the label beats the rest by 0.5 >= 0.1: no loss. Row 1: the
    # runner-up is 0.05 behind, so 0.05 short of the margin. Row 2 has no label.
    has = jnp.array([1.0, 1.0, 0.0])
    got = float(dqn.margin_loss(q, valid, label, has, 0.1))
    assert got == pytest.approx((0.0 + 0.05) / 2, abs=1e-6)
    assert float(dqn.margin_loss(q, valid, label, jnp.zeros(3), 0.1)) == 0.0


def test_dqn_margin_loss_pulls_the_labelled_choice_to_the_top():
    rng = np.random.default_rng(4)
    net, cfg = PlannerNet(TINY_PLANNER), dqn.DQNConfig(lr=3e-3, target_tau=0.0, margin_weight=1.0)
    state = dqn.init_dqn_state(net, cfg, (6, 6, 6), jax.random.key(5))
    batch = _batch(rng)._replace(reward=np.zeros(16, np.float32), discount=np.zeros(16, np.float32))
    label = rng.integers(0, 48, 16).astype(np.int32)
    update = dqn.make_dqn_update(net, cfg)
    for _ in range(100):
        state, metrics = update(state, batch, label, np.ones(16, bool), 0.0, False)
    q = np.asarray(jax.jit(net.apply)(state.params, batch.grid, batch.tokens, batch.mask))
    assert (q.argmax(-1) == label).mean() > 0.9 and float(metrics["margin_loss"]) < 0.05


def test_margin_scale_weights_the_margin_loss():
    rng = np.random.default_rng(6)
    net, cfg = PlannerNet(TINY_PLANNER), dqn.DQNConfig(lr=0.0, margin_weight=2.0)
    batch, label, has = _batch(rng), rng.integers(0, 48, 16).astype(np.int32), np.ones(16, bool)
    update = dqn.make_dqn_update(net, cfg)

    def losses(margin_scale):  # from the same initial state (the update donates its state)
        state = dqn.init_dqn_state(net, cfg, (6, 6, 6), jax.random.key(7))
        return update(state, batch, label, has, 0.0, False, margin_scale)[1]

    full, half, off = losses(1.0), losses(0.5), losses(0.0)
    td = float(full["loss"]) - 2.0 * float(full["margin_loss"])
    assert float(full["margin_loss"]) > 0.01
    assert float(half["loss"]) == pytest.approx(td + 1.0 * float(full["margin_loss"]), rel=1e-5)
    assert float(off["loss"]) == pytest.approx(td, rel=1e-5)


def _batch(rng, b=16, size=(6, 6)):
    grid = rng.integers(0, 3, (b, *size, 6)).astype(np.uint8)
    valid = np.ones((b, 48), bool)
    return dqn.Batch(grid, rng.integers(2, 20, (b, 5)).astype(np.int32), np.ones((b, 5), bool), valid,
                     rng.integers(0, 48, b).astype(np.int32), rng.random(b).astype(np.float32),
                     np.where(rng.random(b) < 0.3, 0.0, 0.9).astype(np.float32), grid[::-1].copy(), valid)


def test_dqn_target_is_double_q_with_the_bonus_on_the_taken_choice():
    rng = np.random.default_rng(0)
    net, cfg = PlannerNet(TINY_PLANNER), dqn.DQNConfig(lr=0.0)
    state = dqn.init_dqn_state(net, cfg, (6, 6, 6), jax.random.key(1))
    state = state.replace(target_params=jax.tree.map(lambda p: p * 1.5, state.params))  # differ from online
    batch = _batch(rng)
    label = rng.integers(0, 48, 16).astype(np.int32)
    has = rng.random(16) < 0.5
    apply = jax.jit(net.apply)  # eagerly, every op of the GRU scan compiles on its own
    online_next = np.asarray(apply(state.params, batch.next_grid, batch.tokens, batch.mask))
    target_next = np.asarray(apply(state.target_params, batch.next_grid, batch.tokens, batch.mask))
    best = online_next.argmax(-1)
    bonus = 0.3 * has * dqn.match_matrix()[batch.action, label]
    expected = batch.reward + bonus + batch.discount * target_next[np.arange(16), best]
    update = dqn.make_dqn_update(net, cfg)
    _, metrics = update(state, batch, label, has, 0.3, False)
    assert float(metrics["target"]) == pytest.approx(float(expected.mean()), rel=1e-4)
    assert float(metrics["bonus"]) == pytest.approx(float(bonus.mean()), rel=1e-4)


def test_literal_bonus_compares_with_the_greedy_choice():
    rng = np.random.default_rng(1)
    net, cfg = PlannerNet(TINY_PLANNER), dqn.DQNConfig(lr=0.0)
    state = dqn.init_dqn_state(net, cfg, (6, 6, 6), jax.random.key(2))
    batch = _batch(rng)
    greedy = np.asarray(jax.jit(net.apply)(state.params, batch.grid, batch.tokens, batch.mask)).argmax(-1)
    has = np.ones(16, bool)
    _, metrics = dqn.make_dqn_update(net, cfg)(state, batch, greedy.astype(np.int32), has, 0.5, True)
    assert float(metrics["bonus"]) == pytest.approx(0.5)  # the label equals the greedy choice everywhere


def test_dqn_update_fits_a_fixed_batch():
    rng = np.random.default_rng(2)
    net, cfg = PlannerNet(TINY_PLANNER), dqn.DQNConfig(lr=3e-3, target_tau=0.0)
    state = dqn.init_dqn_state(net, cfg, (6, 6, 6), jax.random.key(3))
    batch = _batch(rng)._replace(discount=np.zeros(16, np.float32))  # targets = rewards: a regression
    update = dqn.make_dqn_update(net, cfg)
    no_label = np.zeros(16, np.int32), np.zeros(16, bool)
    losses = []
    for _ in range(150):
        state, metrics = update(state, batch, *no_label, 0.0, False)
        losses.append(float(metrics["loss"]))
    assert losses[-1] < 0.1 * losses[0]


def test_epsilon_schedule():
    cfg = dqn.DQNConfig(eps_start=1.0, eps_end=0.1, eps_fraction=0.5)
    assert dqn.epsilon(cfg, 0, 100) == 1.0
    assert dqn.epsilon(cfg, 25, 100) == pytest.approx(0.55)
    assert dqn.epsilon(cfg, 80, 100) == pytest.approx(0.1)
    # A fraction above 1: a 100-frame run explores as the first 100 frames of a 1,000-frame one.
    short, long = dqn.DQNConfig(eps_fraction=2.5), dqn.DQNConfig(eps_fraction=0.25)
    for frames in (0, 30, 99):
        assert dqn.epsilon(short, frames, 100) == pytest.approx(dqn.epsilon(long, frames, 1000))


def test_teacher_schedule_anneals_the_margin_only_when_asked():
    plain = PlannerTrainConfig(advice="direct", bonus=0.2)
    assert bonus_scale(plain, 10**6) == 0.2 and margin_scale(plain, 10**6) == 1.0
    bonus_only = PlannerTrainConfig(advice="direct", bonus=0.2, bonus_anneal_frames=1000)
    assert bonus_scale(bonus_only, 250) == pytest.approx(0.15) and bonus_scale(bonus_only, 2000) == 0.0
    assert margin_scale(bonus_only, 2000) == 1.0
    both = PlannerTrainConfig(advice="direct", bonus=0.2, bonus_anneal_frames=1000, anneal_margin=True)
    assert margin_scale(both, 250) == pytest.approx(0.75) and margin_scale(both, 1000) == 0.0
    assert bonus_scale(both, 250) == pytest.approx(0.15)


def test_teacher_is_heard_until_bonus_and_margin_are_both_annealed():
    both = PlannerTrainConfig(advice="direct", bonus=0.2, bonus_anneal_frames=1000, anneal_margin=True)
    assert teacher_heard(both, 999) and not teacher_heard(both, 1000)
    bonus_only = PlannerTrainConfig(advice="direct", bonus=0.2, bonus_anneal_frames=1000)  # the margin loss still uses labels
    assert teacher_heard(bonus_only, 10**6)
    no_margin = PlannerTrainConfig(advice="direct", bonus=0.2, bonus_anneal_frames=1000, dqn=dqn.DQNConfig(margin_weight=0.0))
    assert teacher_heard(no_margin, 999) and not teacher_heard(no_margin, 1000)


def test_greedy_choices_of_some_envs_are_those_of_the_whole_batch():
    """Decisions run the Q network on the waiting envs only (padded to at least two rows): the
    same choices as on every env at once."""
    from jaxhrl.planner import evaluation
    from jaxhrl.planner.learner import Learner

    learner = Learner(PlannerTrainConfig(env="BabyAI-GoToImpUnlock-v0"))
    state, q_values, cfg = learner.state, learner.q_values, learner.cfg
    skills = load_skills()
    vec = VecEnv(cfg.env, 8, lambda i, e: envs.train_seed(2, i, e), skills.view, obs=skills.obs)
    runner = OptionRunner(vec, skills, skills.params, 64, 0.99, jax.random.key(0))
    inputs = evaluation.decision_inputs(runner)
    q_all = np.asarray(q_values(state.params, *inputs))
    for idx in ([3], [0, 5], [1, 2, 7], np.arange(8)):
        choices, valid = evaluation.greedy_choices(runner, q_values, state.params, True, np.asarray(idx))
        np.testing.assert_array_equal(choices, q_all[idx].argmax(-1))
        np.testing.assert_array_equal(valid, inputs[3][idx])
