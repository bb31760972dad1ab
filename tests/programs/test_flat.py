"""The flat baselines: full observations equal to minigrid's FullyObsWrapper, and train/flat.py end to end."""

import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from minigrid.wrappers import FullyObsWrapper
from support import CACHE, ROOT, last_line

from jaxhrl.env import envs
from jaxhrl.env.vecenv import VecEnv


@pytest.mark.parametrize("env_id", ["BabyAI-GoToImpUnlock-v0", "BabyAI-UnblockPickup-v0"])
@pytest.mark.parametrize("fast", [True, False])
def test_full_observation_equals_fully_obs_wrapper(env_id, fast):
    """300 random steps of 4 envs (pickups, drops and toggles included, episodes ending by
    auto-reset): every image equals FullyObsWrapper's on twin envs fed the same actions and seeds."""
    n, seed_fn = 4, lambda i, e: 1000 * i + e
    vec = VecEnv(env_id, n, seed_fn, obs="full", fast=fast)
    twins = [FullyObsWrapper(gym.make(env_id).unwrapped) for _ in range(n)]
    episode = [0] * n
    image = vec.reset().image
    ref = [envs.quiet_reset(t, seed_fn(i, 0))["image"] for i, t in enumerate(twins)]
    rng = np.random.default_rng(0)
    for step in range(300):
        np.testing.assert_array_equal(image, np.stack(ref), err_msg=f"step {step}")
        actions = rng.integers(0, 7, n)
        result = vec.step(actions)
        image = result.obs.image
        for i, twin in enumerate(twins):
            obs, _, terminated, truncated, _ = twin.step(int(actions[i]))
            if terminated or truncated:
                episode[i] += 1
                obs = envs.quiet_reset(twin, seed_fn(i, episode[i]))
            ref[i] = obs["image"]
    assert image.shape == (n, 22, 22, 3)


def test_tiny_flat_run_and_bad_input(tmp_path):
    run_dir = tmp_path / "flat"
    env = {**os.environ, "JAX_PLATFORMS": "cpu", **CACHE}
    args = [sys.executable, str(ROOT / "train" / "flat.py"), "--env", "BabyAI-GoToObj-v0", "--algo", "a2c",
            "--frames", "128", "--log-interval", "128", "--eval-episodes", "2", "--no-progress",
            "--a2c.num-envs", "4", "--a2c.num-steps", "16", "--a2c.recurrence", "8",
            "--net.memory", "16", "--net.conv", "4", "8", "8", "--net.goal", "16", "--run-dir", str(run_dir)]
    out = subprocess.run(args, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    line = last_line(out.stdout)
    for key in ("frames", "fps", "eval/success_rate", "eval/return_mean"):
        assert key in line, key
    saved = json.loads((run_dir / "config.json").read_text())
    assert "skill" not in saved  # a training mode, not a skill
    assert (saved["obs"], saved["eval_greedy"], saved["algo"]) == ("full", True, "a2c")

    bad = subprocess.run([*args[:2], "--env", "BabyAI-Nope-v0", "--run-dir", str(tmp_path / "x")],
                         capture_output=True, text=True, env=env, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    assert not (tmp_path / "x").exists()
