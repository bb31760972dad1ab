"""Helpers shared by the test modules: the repository root, the tiny skill-run flags, and
running a program in a subprocess with the shared XLA cache."""

import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
TINY = [
    "--skill", "goto", "--env", "BabyAI-GoToObj-v0", "--view", "7", "--log-interval", "256",
    "--eval-episodes", "4", "--no-progress", "--ppo.num-envs", "8", "--ppo.num-steps", "16",
    "--ppo.recurrence", "8", "--ppo.minibatches", "2", "--ppo.epochs", "1", "--net.memory", "16",
    "--net.conv", "4", "8", "8", "--net.goal", "16",
]


# The persistent XLA cache of conftest.py, for the subprocesses too (repeat compiles become hits).
CACHE = {"JAX_COMPILATION_CACHE_DIR": str(ROOT / ".pytest_cache" / "jax"),
         "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0.2"}


def run(script, *args, timeout=300):
    """train/<script> (the thin wrapper of the program) in a subprocess (CPU, the shared XLA cache),
    output captured."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu", **CACHE}
    return subprocess.run([sys.executable, str(ROOT / "train" / script), *args], capture_output=True,
                          text=True, env=env, timeout=timeout)
