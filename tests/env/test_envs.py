import numpy as np
import pytest
from minigrid.core.constants import OBJECT_TO_IDX

from jaxhrl.env import envs
from jaxhrl.env.vecenv import VecEnv

# (env id, grid width, grid height): several sizes, not only 22x22.
GRIDS = [
    ("BabyAI-GoToObj-v0", 8, 8),
    ("BabyAI-GoToLocalS5N2-v0", 5, 5),
    ("BabyAI-KeyCorridorS3R1-v0", 7, 3),
    ("BabyAI-OpenTwoDoors-v0", 16, 16),
    ("BabyAI-GoToImpUnlock-v0", 22, 22),
    ("MiniGrid-DoorKey-5x5-v0", 5, 5),
]


@pytest.mark.parametrize("env_id,width,height", GRIDS)
@pytest.mark.parametrize("view", [7, 11])
def test_observation_shapes(env_id, width, height, view):
    env = envs.make_env(env_id, view)
    obs = envs.quiet_reset(env, 0)
    assert obs["image"].shape == (view, view, 3) and obs["image"].dtype == np.uint8
    grid = envs.full_grid(env)
    assert (env.width, env.height) == (width, height)
    assert grid.shape == (width, height, envs.FULL_GRID_CHANNELS) and grid.dtype == np.uint8
    assert (grid[..., 3] > 0).sum() == 1  # exactly one agent cell


def test_partial_view_is_minigrids_own_encoding_with_occlusion():
    env = envs.make_env("BabyAI-GoToImpUnlock-v0", 11)
    obs = envs.quiet_reset(env, 3)
    rng = np.random.default_rng(0)
    occluded = 0
    for _ in range(50):
        obs, *_ = env.step(int(rng.integers(0, 6)))
        grid, vis = env.gen_obs_grid(11)
        np.testing.assert_array_equal(obs["image"], grid.encode(vis))
        # Cells inside the grid hidden behind walls: minigrid's process_vis occlusion at work.
        occluded += int((obs["image"][..., 0] == OBJECT_TO_IDX["unseen"]).sum())
    assert occluded > 0


def test_full_grid_encodes_agent_direction_and_carried_object():
    env = envs.make_env("BabyAI-GoToObj-v0")
    envs.quiet_reset(env, 0)
    grid = envs.full_grid(env)
    x, y = env.agent_pos
    assert grid[x, y, 3] == 1 + env.agent_dir
    assert tuple(grid[x, y, 4:6]) == (0, 0)
    from minigrid.core.world_object import Key

    env.carrying = Key("blue")
    grid = envs.full_grid(env)
    assert tuple(grid[x, y, 4:6]) == (OBJECT_TO_IDX["key"], 2)
    np.testing.assert_array_equal(grid[..., :3], env.grid.encode())


def test_reward_on_success_is_minigrids_formula():
    from minigrid.utils.baby_ai_bot import BabyAIBot

    env = envs.make_env("BabyAI-GoToLocal-v0")
    for seed in range(5):
        envs.quiet_reset(env, seed)
        bot = BabyAIBot(env)
        terminated = truncated = False
        while not (terminated or truncated):
            _, reward, terminated, truncated, _ = env.step(bot.replan())
        assert terminated and envs.success(reward, terminated)
        assert reward == pytest.approx(1 - 0.9 * env.step_count / env.max_steps)


def test_time_limit_is_truncation_not_termination():
    env = envs.make_env("BabyAI-GoToObj-v0")
    envs.quiet_reset(env, 0)
    for t in range(env.max_steps):
        _, reward, terminated, truncated, _ = env.step(6)  # 'done' is a no-op in BabyAI
        assert not terminated
    assert truncated and reward == 0


def test_vecenv_resets_in_the_same_step_and_keeps_final_observation():
    vec = VecEnv("BabyAI-GoToObj-v0", 2, lambda i, e: envs.train_seed(0, i, e))
    vec.reset()
    for t in range(64):
        step = vec.step(np.full(2, 6))
    assert step.truncated.all() and not step.terminated.any()
    assert (vec.episodes == 2).all()
    for i, env in enumerate(vec.envs):  # the returned obs is the new episode's first
        assert env.step_count == 0
        grid, vis = env.gen_obs_grid(11)
        np.testing.assert_array_equal(step.obs.image[i], grid.encode(vis))
    assert not np.array_equal(step.final_obs.image, step.obs.image)


def test_seeding_is_deterministic_and_eval_seeds_are_held_out():
    a = VecEnv("BabyAI-GoToLocal-v0", 3, lambda i, e: envs.train_seed(7, i, e)).reset()
    b = VecEnv("BabyAI-GoToLocal-v0", 3, lambda i, e: envs.train_seed(7, i, e)).reset()
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.tokens, b.tokens)
    train = {envs.train_seed(s, i, e) for s in range(3) for i in range(8) for e in range(50)}
    assert max(train) < envs.EVAL_SEED_BASE <= min(envs.eval_seed(k) for k in range(1000))
    assert len(train) == 3 * 8 * 50  # distinct levels per env and episode


def test_reset_does_not_print(capsys):
    env = envs.make_env("BabyAI-GoToImpUnlock-v0")
    for seed in range(20):
        envs.quiet_reset(env, seed)
    assert capsys.readouterr().out == ""


def test_unknown_env_id_is_a_value_error():
    with pytest.raises(ValueError, match="unknown environment"):
        envs.make_env("BabyAI-NoSuchLevel-v0")


@pytest.mark.parametrize("env_id,width,height", GRIDS)
def test_grid_image_pads_any_grid_with_walls_and_keeps_what_is_carried(env_id, width, height):
    from minigrid.core.world_object import Ball

    env = envs.make_env(env_id)
    envs.quiet_reset(env, 0)
    image = envs.grid_image(env, 22)
    assert image.shape == (22, 22, 3) and image.dtype == np.uint8
    x, y = env.agent_pos
    expected = env.grid.encode()
    expected[x, y] = (OBJECT_TO_IDX["agent"], 0, env.agent_dir)
    np.testing.assert_array_equal(image[:width, :height], expected)
    assert (image[width:, :, 0] == OBJECT_TO_IDX["wall"]).all() and (image[:, height:, 0] == OBJECT_TO_IDX["wall"]).all()
    env.unwrapped.carrying = Ball("purple")
    cell = envs.grid_image(env, 22)[x, y]
    assert tuple(cell) == (OBJECT_TO_IDX["agent"], 3, env.agent_dir + 4 * envs.CARRIED_KINDS["ball"])
    assert cell[2] < envs.GRID_STATE_IDS
    with pytest.raises(ValueError, match="does not fit"):
        envs.grid_image(env, min(width, height) - 1)


def test_vecenv_grid_images_fast_equal_slow():
    images = {}
    for fast in (True, False):
        vec = VecEnv("BabyAI-GoToImpUnlock-v0", 2, lambda i, e: 100 + 10 * i + e, 22, fast=fast, obs="grid")
        frames = [vec.reset().image]
        rng = np.random.default_rng(0)
        for _ in range(40):
            frames.append(vec.step(rng.integers(0, 6, 2)).obs.image)
        images[fast] = np.stack(frames)
    assert images[True].shape == (41, 2, 22, 22, 3)
    np.testing.assert_array_equal(images[True], images[False])
