"""Reachability, the bot guard, and the skill levels that start mid-episode in the test levels."""

import time

import pytest

from jaxhrl.env import envs, grammar, midway, verifiers
from jaxhrl.env.bot import BotTimeout, time_limit
from jaxhrl.env.reachability import achievable_goals


def test_achievable_goals_respect_locked_doors_and_keys():
    env = envs.make_env("BabyAI-UnlockLocal-v0")
    envs.quiet_reset(env, 0)
    doors = [c for c in env.grid.grid if c is not None and c.type == "door"]
    locked = [d for d in doors if d.is_locked]
    assert len(locked) == 1
    color = locked[0].color
    assert achievable_goals(env, "unlock") == [grammar.index("unlock", color, "door")]  # its key is in the room
    assert grammar.index("open", color, "door") not in achievable_goals(env, "open")  # locked: not "open"
    assert grammar.index("pickup", color, "key") in achievable_goals(env, "pickup")
    # Without the key the room behind the locked door stays out of reach.
    for cell in env.grid.grid:
        if cell is not None and cell.type == "key":
            env.grid.grid[env.grid.grid.index(cell)] = None
    assert achievable_goals(env, "unlock") == []


def test_time_limit_interrupts_a_hung_call():
    with pytest.raises(BotTimeout):
        with time_limit(0.05):
            time.sleep(1)


@pytest.mark.parametrize("level", list(midway.TEST_LEVELS))
def test_midway_levels_start_mid_episode_with_an_achievable_goal(level):
    skills = midway.TEST_LEVELS[level][2]
    carried = started_late = 0
    for skill in skills:
        env = envs.make_env(midway.env_id(skill, level))
        for seed in range(6):
            obs = envs.quiet_reset(env, seed)
            u = env.unwrapped
            choice = grammar.parse(obs["mission"])
            assert choice is not None and grammar.CHOICES[choice].skill == skill
            assert choice in achievable_goals(u, skill) and not verifiers.achieved(u, choice)
            assert (u.step_count, u.max_steps) == (0, 128)  # the skill's own budget, from here
            carried += u.carrying is not None
            started_late += any(c is not None and c.type == "door" and c.is_open for c in u.grid.grid)
    assert started_late > 0  # the bot's prefix opened doors on the way (mid-episode states)
    if level == "GoToObjMazeOpen":
        assert "open" not in skills and "unlock" not in skills  # every door is open there


def test_midway_levels_are_deterministic_per_seed_and_pose_the_verifier():
    env_id = midway.env_id("pickup", "UnblockPickup")
    a, b = envs.make_env(env_id), envs.make_env(env_id)
    for seed in (3, 4):
        oa, ob = envs.quiet_reset(a, seed), envs.quiet_reset(b, seed)
        assert oa["mission"] == ob["mission"] and tuple(a.unwrapped.agent_pos) == tuple(b.unwrapped.agent_pos)
        assert (oa["image"] == ob["image"]).all()
    choice = grammar.parse(a.unwrapped.mission)
    assert a.unwrapped.instrs.verify_action(a.unwrapped.actions.left) == (
        "success" if verifiers.achieved(a, choice) else "continue")


@pytest.mark.parametrize("skill,level", [("goto", "GoToImpUnlock"), ("pickup", "UnblockPickup")])
def test_skipping_the_prefix_observations_reaches_the_same_state(skill, level):
    fast, slow = envs.make_env(midway.env_id(skill, level)), envs.make_env(midway.env_id(skill, level))
    slow.unwrapped.skip_prefix_obs = False
    for seed in range(4):
        of, os_ = envs.quiet_reset(fast, seed), envs.quiet_reset(slow, seed)
        f, s = fast.unwrapped, slow.unwrapped
        assert of["mission"] == os_["mission"] and (of["image"] == os_["image"]).all()
        assert (f.grid.encode() == s.grid.encode()).all() and tuple(f.agent_pos) == tuple(s.agent_pos)
        assert f.agent_dir == s.agent_dir and str(f.carrying) == str(s.carrying)
        assert "gen_obs" not in vars(f)  # the environment observes again after the prefix
