"""The imitation warm start: the bot as a per-step expert, the BC loss/update, and a CLI run."""

import json
import shutil

import jax
import numpy as np
import pytest
from conftest import TINY_NET, VIEW, copy_state, random_rollout
from support import TINY, repeated_colour_unlock_levels, run

from jaxhrl.env import envs, levels, verifiers
from jaxhrl.env.vecenv import VecEnv
from jaxhrl.nets.actor_critic import ActorCritic
from jaxhrl.rl import agent, imitation, learners
from jaxhrl.skills.expert import BotExpert, make_bot

PPO = learners.PPOConfig(num_envs=4, num_steps=8, recurrence=4, minibatches=2, epochs=1)
IMITATION = imitation.ImitationConfig(frames=1, epochs=2, minibatches=2)


@pytest.mark.parametrize("skill", levels.SCENES)
def test_bot_following_its_own_advice_achieves_the_grammar_goal(skill):
    spec = levels.SCENES[skill][1][0]  # a two-room (or larger) level of the skill's second scene
    env = envs.make_env(spec.env_id, 11)
    solved = 0
    for seed in range(5):
        envs.quiet_reset(env, seed)
        bot, taken = make_bot(env), None
        for _ in range(env.max_steps):
            taken = bot.replan(taken)
            _, reward, terminated, truncated, _ = env.step(taken)
            if terminated or truncated:
                break
        solved += terminated and reward > 0 and verifiers.achieved(env, env.instrs.choice)
    assert solved == 5, f"{skill}: {solved}/5"


def test_expert_labels_every_step_and_drives_the_fraction_it_is_given():
    vec = VecEnv(levels.SCENES["goto"][0][3].env_id, 6, lambda i, e: 100 * i + e, 11)
    vec.reset()
    expert = BotExpert(vec.envs, seed=0)
    expert.fraction = 0.0
    labels = expert.advise(np.ones(6, bool), np.zeros(6, np.int32))
    assert (labels >= 0).all() and (labels < 7).all() and not expert.drives.any()
    rng = np.random.default_rng(0)
    for _ in range(20):  # a random learner deviates; the bot keeps advising from where it is
        taken = rng.integers(0, 3, 6).astype(np.int32)
        step = vec.step(taken)
        labels = expert.advise(step.terminated | step.truncated, taken)
        assert (labels >= 0).all()
    expert.fraction = 1.0
    expert.advise(np.ones(6, bool), np.zeros(6, np.int32))
    assert expert.drives.all()
    assert expert.stats()["imitation/labelled"] == 1.0


def test_bc_loss_is_masked_cross_entropy():
    net = ActorCritic(TINY_NET)
    state = agent.init_train_state(net, learners.make_ppo_optimizer(PPO), VIEW, jax.random.key(0))
    ro = random_rollout(1)
    expert = np.random.default_rng(2).integers(-1, 7, ro.action.shape).astype(np.int32)
    ro = ro._replace(expert_action=expert)
    adv = agent.gae(ro.reward, ro.done, ro.value, ro.last_value, PPO.gamma, PPO.gae_lambda)
    seqs = agent.make_sequences(ro, adv, PPO.recurrence)
    _, metrics = imitation.bc_loss(state.params, state.apply_fn, seqs, ro.goal_tokens, ro.goal_mask, IMITATION)
    _, logits, _ = state.apply_fn(state.params, seqs.carry, seqs.image, ro.goal_tokens, ro.goal_mask,
                                  seqs.goal_index, seqs.reset)
    logp = np.asarray(jax.nn.log_softmax(logits))
    target = np.asarray(seqs.expert_action)
    want = np.mean([-logp[r, s, a] for r, s in zip(*np.nonzero(target >= 0)) for a in [target[r, s]]])
    np.testing.assert_allclose(metrics["policy_loss"], want, rtol=1e-5)
    np.testing.assert_allclose(metrics["labelled"], (expert >= 0).mean(), rtol=1e-6)


def test_bc_update_fits_the_expert():
    net = ActorCritic(TINY_NET)
    state = agent.init_train_state(net, learners.make_ppo_optimizer(PPO), VIEW, jax.random.key(0))
    ro = random_rollout(3)
    ro = ro._replace(expert_action=np.random.default_rng(4).integers(0, 7, ro.action.shape).astype(np.int32))
    update = imitation.make_bc_update(IMITATION, PPO)
    first = None
    for i in range(60):
        state, metrics = update(copy_state(state), ro, jax.random.key(i))
        first = metrics["policy_loss"] if first is None else first
    assert metrics["policy_loss"] < 0.5 * first
    assert metrics["expert_accuracy"] > 0.5


def test_expert_fraction_is_annealed_linearly():
    cfg = imitation.ImitationConfig(frames=100, expert_start=1.0, expert_end=0.2)
    assert [round(cfg.expert_fraction(f), 3) for f in (0, 50, 100, 200)] == [1.0, 0.6, 0.2, 0.2]


@pytest.mark.slow
def test_imitation_then_ppo_run_logs_both_phases_and_resumes(tmp_path):
    run_dir = tmp_path / "bc"
    args = [a for a in TINY if a not in ("--env", "BabyAI-GoToObj-v0")]
    args += ["--imitation.frames", "384", "--imitation.epochs", "1"]
    out = run("skills.py", *args, "--frames", "512", "--run-dir", str(run_dir))
    assert out.returncode == 0, out.stderr
    lines = [json.loads(ln) for ln in (run_dir / "metrics.jsonl").read_text().splitlines()]
    # 128 frames per update: intervals end at 256, at the end of imitation (384) and at 512
    assert [(ln["frames"], ln["phase"]) for ln in lines] == [(256, "imitation"), (384, "imitation"), (512, "ppo")]
    assert lines[0]["imitation/labelled"] > 0.9 and "loss/expert_accuracy" in lines[0]
    assert "loss/approx_kl" in lines[-1] and "imitation/labelled" not in lines[-1]
    out = run("skills.py", *args, "--frames", "640", "--run-dir", str(run_dir), "--resume")
    assert out.returncode == 0, out.stderr
    lines = [json.loads(ln) for ln in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [(ln["frames"], ln["phase"]) for ln in lines][-1] == (640, "ppo")


def test_bots_fed_from_the_observation_cache_see_and_act_as_with_their_own_view():
    vec = VecEnv(levels.SCENES["unlock"][2][1].env_id, 4, lambda i, e: 7 * i + e, 11)
    vec.reset()
    fed = BotExpert(vec.envs, seed=0, cache=vec.cache)
    own = BotExpert(vec.envs, seed=0)
    rng = np.random.default_rng(1)
    reset, taken = np.ones(4, bool), np.zeros(4, np.int32)
    for _ in range(60):
        labels = fed.advise(reset, taken)
        np.testing.assert_array_equal(labels, own.advise(reset, taken))
        for a, b in zip(fed.bots, own.bots):
            if a is not None and b is not None:
                np.testing.assert_array_equal(a.vis_mask, b.vis_mask)
        taken = np.where(rng.random(4) < 0.3, rng.integers(0, 6, 4), np.maximum(labels, 0)).astype(np.int32)
        step = vec.step(taken)
        reset = step.terminated | step.truncated


@pytest.mark.parametrize("env_id", [levels.SCENES["goto"][3][2].env_id, levels.SCENES["unlock"][3][2].env_id])
def test_fast_bot_acts_as_minigrids_bot(env_id):
    from minigrid.utils.baby_ai_bot import BabyAIBot

    from jaxhrl.env.bot import BotTimeout, time_limit

    env = envs.make_env(env_id, 11)
    rng = np.random.default_rng(0)
    for seed in range(3):
        envs.quiet_reset(env, seed)
        fast, slow = make_bot(env), make_bot(env, bot_class=BabyAIBot)
        taken = None
        for _ in range(80):
            try:
                with time_limit(5.0):
                    want = slow.replan(taken)
            except (BotTimeout, Exception):
                break  # the original fails or loops on some states
            assert fast.replan(taken) == want
            np.testing.assert_array_equal(fast.vis_mask, slow.vis_mask)  # it explored the same cells
            taken = int(rng.integers(0, 6)) if rng.random() < 0.2 else want
            _, _, terminated, truncated, _ = env.step(taken)
            if terminated or truncated:
                break


@pytest.mark.slow
def test_whole_grid_skill_imitates_the_route_expert_and_is_a_skill_the_planner_can_load(tmp_path):
    from jaxhrl.skills.frozen import load_skills

    args = list(TINY)
    args[args.index("--view") + 1], args[args.index("--net.memory") + 1] = "8", "0"
    args[args.index("--env") + 1] = "JaxHRL-Goto-1x1-N1-v0"  # 8x8
    args += ["--obs", "grid", "--net.arch", "grid", "--net.channels", "8",
             "--imitation.expert", "route", "--imitation.frames", "512", "--imitation.epochs", "1",
             "--imitation.demo-frames", "256", "--imitation.demo-epochs", "2", "--imitation.demo-batch", "64",
             "--imitation.demo-workers", "1"]
    out = run("skills.py", *args, "--frames", "512", "--run-dir", str(tmp_path / "goto"))
    assert out.returncode == 0, out.stderr
    lines = [json.loads(ln) for ln in (tmp_path / "goto" / "metrics.jsonl").read_text().splitlines()]
    # Offline cloning first (its own line and checkpoint at the demonstrations' frames), then DAgger.
    assert [(ln["frames"], ln["phase"]) for ln in lines] == [(256, "demonstrations"), (512, "imitation")]
    assert lines[0]["bc/demo_frames"] == 256 and len(lines[0]["bc/held_out_curve"]) == 2
    with np.load(tmp_path / "goto" / "demos.npz") as saved:
        assert saved["image"].shape == (256, 8, 8, 3) and (saved["action"] >= 0).all()
    assert lines[-1]["imitation/labelled"] == 1.0  # a route exists in every one-room level
    assert "imitation/bot_failures" not in lines[-1] and lines[-1]["loss/expert_accuracy"] > 0
    (tmp_path / "goto" / "demos.npz").unlink()
    for skill in ("open", "pickup", "unlock"):  # the same run under every skill's name: one skill set
        shutil.copytree(tmp_path / "goto", tmp_path / skill)
    skills = load_skills(tmp_path)
    assert (skills.obs, skills.view) == ("grid", 8)
    # A grid larger than the canvas is refused with one line, before anything is written.
    out = run("skills.py", *args, "--env", "BabyAI-GoToImpUnlock-v0", "--run-dir", str(tmp_path / "big"))
    assert out.returncode == 2 and "does not fit --view 8" in out.stderr and len(out.stderr.splitlines()) == 1
    assert not (tmp_path / "big").exists()
    out = run("skills.py", *args, "--imitation.demo-envs", "JaxHRL-Goto-1x1-N1-v0", "BabyAI-GoToImpUnlock-v0",
              "--run-dir", str(tmp_path / "big"))  # a demonstration level is checked like --env
    assert out.returncode == 2 and "does not fit --view 8" in out.stderr and not (tmp_path / "big").exists()


def test_a_demonstration_mixture_splits_its_frames_equally_over_the_levels_in_order():
    from minigrid.core.constants import OBJECT_TO_IDX

    from jaxhrl.skills import demos

    mix = demos.generate_mixture(["JaxHRL-Goto-1x1-N1-v0", "JaxHRL-Goto-Midway-GoToObjMazeOpen-T128-v0"], 101,
                                 seed=3, noise=0.25, canvas=22, workers=1)
    assert mix["image"].shape == (101, 22, 22, 3) and (mix["action"] >= 0).all()
    beyond_8x8 = mix["image"][:, 8:, :, 0]  # object ids outside the one-room level's grid: all padding walls
    wall = OBJECT_TO_IDX["wall"]
    assert (beyond_8x8[:51] == wall).all() and not (beyond_8x8[51:] == wall).all()


def test_noise_with_the_hand_actions_makes_the_expert_demonstrate_putting_down_a_wrong_object():
    from jaxhrl.env.route import DROP
    from jaxhrl.skills import demos

    # Every step random: with the moves alone the agent never holds anything, so the expert never
    # drops; with pickup, drop and toggle among them it picks up distractors, and the labels then
    # show the expert getting rid of them before its goal.
    level = "JaxHRL-Pickup-1x1-N3-v0"
    moves = demos.generate(level, 1024, seed=3, noise=1.0, canvas=8)
    hands = demos.generate(level, 1024, seed=3, noise=1.0, canvas=8, noise_actions=6)
    assert not (moves["action"] == DROP).any()
    assert (hands["action"] == DROP).sum() >= 5


def test_cloning_with_a_decaying_rate_fits_the_demonstrations_and_leaves_the_online_optimiser_alone():
    from jaxhrl.skills import demos

    net = ActorCritic(TINY_NET)
    state = agent.init_train_state(net, learners.make_ppo_optimizer(PPO), VIEW, jax.random.key(0))
    rng = np.random.default_rng(5)
    n = 256
    data = {"image": rng.integers(0, 3, (n, VIEW, VIEW, 3)).astype(np.uint8),
            "goal": rng.integers(0, 48, n).astype(np.int32)}
    data["action"] = np.full(n, 2, np.int32)  # the expert always moves forward
    before = jax.tree.map(np.asarray, state.opt_state)
    cloned, metrics = demos.clone(copy_state(state), net, data, epochs=6, batch=32, seed=1, lr_decay=(3e-3, 0.5))
    assert cloned.tx is state.tx  # the online phase's optimiser, its moments untouched
    unchanged = jax.tree.map(lambda a, b: np.array_equal(a, np.asarray(b)), before, cloned.opt_state)
    assert all(jax.tree.leaves(unchanged))
    assert metrics["bc/epochs"] == 6 and metrics["bc/train_accuracy"] == 1.0
    assert metrics["bc/held_out_curve"][-1] == 1.0
    moved = jax.tree.map(lambda a, b: not np.allclose(a, b), state.params, cloned.params)
    assert any(jax.tree.leaves(moved))


def test_dagger_frames_are_driven_by_the_learner_and_labelled_by_the_expert():
    import dataclasses

    from jaxhrl.skills import demos
    from jaxhrl.skills.config import SkillTrainConfig, network_config

    cfg = SkillTrainConfig(skill="goto", run_dir="r", env="JaxHRL-Goto-1x1-N1-v0", obs="grid", view=8,
                           net=dataclasses.replace(TINY_NET, arch="grid", memory=0, channels=8))
    net = ActorCritic(network_config(cfg))
    state = agent.init_train_state(net, learners.make_ppo_optimizer(PPO), (8, 8), jax.random.key(0))
    head = state.params["params"]["actor_out"]
    spin = {**head, "bias": head["bias"].at[0].set(1e4)}  # the learner only ever turns left
    params = {**state.params, "params": {**state.params["params"], "actor_out": spin}}
    frames = 32 * 6  # six steps of each of the 32 envs, all inside their first episode
    driven = demos.generate(cfg.env, frames, seed=3, noise=0.0, canvas=8, learner=(net.cfg, params))
    expert = demos.generate(cfg.env, frames, seed=3, noise=0.0, canvas=8)
    assert driven["image"].shape == (frames, 8, 8, 3) and (driven["action"] >= 0).all()
    # Spinning in place, each env shows at most its 4 headings; the expert walks to its goal.
    assert len(np.unique(driven["image"].reshape(frames, -1), axis=0)) <= 4 * 32
    assert len(np.unique(expert["image"].reshape(frames, -1), axis=0)) > 4 * 32
    assert (driven["action"] != 0).any()  # the labels are the expert's, not the learner's

    both = demos.aggregate(expert, driven)
    assert both["image"].shape[0] == 2 * frames and both["learner_driven"].sum() == frames
    assert not both["learner_driven"][:frames].any()
    _, metrics = demos.clone(state, net, both, epochs=1, batch=32, seed=1, held_out=0.25)
    assert 0 <= metrics["bc/held_out_accuracy_learner_driven"] <= 1
    assert 0 <= metrics["bc/held_out_accuracy_expert_driven"] <= 1


def test_bot_expert_unlocks_the_locked_door_where_door_colours_repeat():
    env, found = repeated_colour_unlock_levels()
    for seed, cell in found:
        envs.quiet_reset(env, seed)
        bot, taken = make_bot(env, knows_region=True), None
        for _ in range(256):
            taken = bot.replan(taken)
            _, reward, terminated, truncated, _ = env.step(taken)
            if terminated or truncated:
                break
        assert terminated and reward > 0, seed
        assert env.unwrapped.grid.get(*cell).is_open and tuple(env.unwrapped.front_pos) == cell, seed


def test_demonstrations_are_the_same_with_the_route_maps_kept_between_frames(monkeypatch):
    from jaxhrl.env import route
    from jaxhrl.skills import demos

    class Recomputed(route.RouteCache):  # every map searched afresh, as on a frame of its own
        def get(self, grid, targets, carrying, tag, through=False):
            return route.route_distances(grid, targets, carrying, through)

    level = "JaxHRL-Unlock-3x3-N18-L1-Far-T128-v0"  # keys picked up and doors opened: the grids change
    kept = demos.generate(level, 600, seed=5, noise=0.2, canvas=22, num_envs=4, noise_actions=6)
    monkeypatch.setattr(route, "RouteCache", Recomputed)
    afresh = demos.generate(level, 600, seed=5, noise=0.2, canvas=22, num_envs=4, noise_actions=6)
    for key in ("image", "goal", "action"):
        np.testing.assert_array_equal(kept[key], afresh[key])
