"""The fast observation path is bit-identical to minigrid's own code."""

import numpy as np
import pytest
from minigrid.utils.baby_ai_bot import BabyAIBot

from jaxhrl.env import envs, fast_obs
from jaxhrl.env.vecenv import VecEnv

# (level, who acts): the BabyAI bot makes the events random actions rarely make (unlocking doors,
# carrying keys across rooms, putting objects down); random actions cover the rest.
LEVELS = [
    ("BabyAI-GoToImpUnlock-v0", "random"),
    ("BabyAI-UnlockLocal-v0", "bot"),
    ("BabyAI-KeyCorridorS3R1-v0", "bot"),
    ("BabyAI-PutNextLocal-v0", "bot"),
    ("BabyAI-Open-v0", "bot"),
    ("BabyAI-GoToObj-v0", "random"),
    ("BabyAI-PickupLoc-v0", "random"),
]
STEPS_PER_LEVEL = 800  # x 7 levels x 2 views = 11,200 steps


def _events(before, after):
    """Door/carry transitions between two snapshots of (door states, carrying)."""
    (doors0, carry0), (doors1, carry1) = before, after
    out = set()
    for d0, d1 in zip(doors0, doors1):
        if d0 == 2 and d1 == 0:
            out.add("unlocked")
        elif d0 == 1 and d1 == 0:
            out.add("opened")
        elif d0 == 0 and d1 == 1:
            out.add("closed")
    if carry0 is None and carry1 is not None:
        out.add("picked up")
    if carry0 is not None and carry1 is None:
        out.add("dropped")
    return out


def _snapshot(env):
    doors = [cell.encode()[2] for cell in env.grid.grid if cell is not None and cell.type == "door"]
    return doors, env.carrying


@pytest.mark.parametrize("view", [7, 11])
def test_fast_views_equal_minigrid_on_random_and_bot_steps(view):
    seen_events, seen_dirs, steps = set(), set(), 0
    for level, actor in LEVELS:
        seed_fn = lambda i, e: envs.train_seed(3, i, e)  # noqa: E731
        fast = VecEnv(level, 2, seed_fn, view, fast=True)
        slow = VecEnv(level, 2, seed_fn, view, fast=False)
        assert fast.fast and not slow.fast
        a, b = fast.reset(), slow.reset()
        np.testing.assert_array_equal(a.image, b.image)
        rng = np.random.default_rng(view)
        bots = [BabyAIBot(e) for e in fast.envs]
        for _ in range(STEPS_PER_LEVEL):
            if actor == "bot":
                actions = np.array([bot.replan() for bot in bots])
            else:
                actions = rng.integers(0, 6, 2)
            before = [_snapshot(e) for e in fast.envs]
            got, want = fast.step(actions), slow.step(actions)
            for field in ("reward", "terminated", "truncated"):
                np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
            np.testing.assert_array_equal(got.obs.image, want.obs.image)
            ended = got.terminated | got.truncated
            np.testing.assert_array_equal(got.final_obs.image[ended], want.final_obs.image[ended])
            np.testing.assert_array_equal(got.obs.tokens, want.obs.tokens)
            for i, env in enumerate(fast.envs):
                seen_dirs.add(env.agent_dir)
                if ended[i]:
                    bots[i] = BabyAIBot(env)
                else:
                    seen_events |= _events(before[i], _snapshot(env))
                    np.testing.assert_array_equal(fast.full_grid(i), envs.full_grid(slow.envs[i]))
            steps += 2
    assert steps >= 10_000
    assert seen_dirs == {0, 1, 2, 3}
    assert {"unlocked", "opened", "picked up", "dropped"} <= seen_events, seen_events


def test_visibility_matches_process_vis_on_random_transparency():
    from minigrid.core.grid import Grid
    from minigrid.core.world_object import Wall

    rng = np.random.default_rng(0)
    for size in (3, 5, 7, 11):
        transparent = rng.random((50, size, size)) < 0.7
        got = fast_obs.visibility(transparent)
        for b in range(50):
            grid = Grid(size, size)
            for i, j in zip(*np.nonzero(~transparent[b])):
                grid.set(int(i), int(j), Wall())
            want = grid.process_vis(agent_pos=(size // 2, size - 1))
            np.testing.assert_array_equal(got[b], want)


def test_unsupported_env_falls_back_and_logs_once(caplog):
    caplog.set_level("WARNING", logger="jaxhrl")
    vecs = [VecEnv("MiniGrid-Dynamic-Obstacles-5x5-v0", 1, lambda i, e: e) for _ in range(2)]
    assert not any(v.fast for v in vecs)
    assert sum("do not support" in r.message for r in caplog.records) == 1
    obs = vecs[0].reset()
    assert obs.image.shape == (1, 11, 11, 3)


@pytest.mark.parametrize("level", ["BabyAI-GoToImpUnlock-v0", "BabyAI-UnblockPickup-v0", "BabyAI-Open-v0",
                                   "BabyAI-GoToObjMazeOpen-v0"])
def test_fast_reset_generates_exactly_the_same_levels(level):
    from jaxhrl.env import fast_reset

    stock, fast = envs.make_env(level), envs.make_env(level)
    fast_reset.install(fast)
    for seed in range(40):
        envs.quiet_reset(stock, seed)
        envs.quiet_reset(fast, seed)
        assert stock.mission == fast.mission
        assert tuple(stock.agent_pos) == tuple(fast.agent_pos) and stock.agent_dir == fast.agent_dir
        np.testing.assert_array_equal(fast_reset.encode_grid(fast.grid), stock.grid.encode())
        # and the check agrees after objects were moved around by random play
        rng = np.random.default_rng(seed)
        for _ in range(30):
            fast.step(int(rng.integers(0, 6)))
        assert fast_reset.check_objs_reachable(fast, raise_exc=False) == type(fast).check_objs_reachable(
            fast, raise_exc=False)


@pytest.mark.parametrize("env_id,view", [("BabyAI-GoToImpUnlock-v0", 7), ("BabyAI-UnblockPickup-v0", 11)])
def test_the_fast_bot_marks_the_cells_minigrids_bot_marks_as_seen(env_id, view):
    from jaxhrl.env.bot import FastBabyAIBot

    env = envs.make_env(env_id, view)
    rng = np.random.default_rng(1)
    for seed in range(3):
        envs.quiet_reset(env, seed)
        fast, slow = FastBabyAIBot(env), BabyAIBot(env)
        for _ in range(150):  # random moves, pickups, drops and toggles: doors open, objects carried
            fast.vis_mask[:], slow.vis_mask[:] = False, False
            fast._process_obs(), slow._process_obs()
            np.testing.assert_array_equal(fast.vis_mask, slow.vis_mask)
            _, _, terminated, truncated, _ = env.step(int(rng.integers(0, 6)))
            if terminated or truncated:
                break
