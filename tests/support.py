"""Helpers shared by the test modules: the repository root, the tiny skill-run flags, running a
program in a subprocess with the shared XLA cache, and real grids for the networks."""

import os
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
TINY = [  # the paper's recipe (PPO on the egocentric view), the trainer's own defaults
    "--recipe", "ppo-curriculum", "--skill", "goto", "--env", "BabyAI-GoToObj-v0", "--view", "7", "--log-interval", "256",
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


def repeated_colour_unlock_levels(count: int = 3):
    """Unlock levels on GoToImpUnlock's grid where another door, not locked, shares the locked
    door's colour: (env, [(seed, the locked door's cell)])."""
    from jaxhrl.env import envs, levels

    env = envs.make_env(levels.impunlock_env_id("unlock"))
    found = []
    for seed in range(200):
        envs.quiet_reset(env, seed)
        color = env.unwrapped.instrs.choice.color
        doors = [c for c in env.unwrapped.grid.grid if c is not None and c.type == "door" and c.color == color]
        locked = [d for d in doors if d.is_locked]
        if len(locked) == 1 and len(doors) > 1:
            found.append((seed, tuple(int(v) for v in locked[0].cur_pos)))
            if len(found) == count:
                return env, found
    raise AssertionError("no level with a repeated door colour")


def grid_images(t: int = 2, b: int = 2, canvas: int = 10):
    """Whole-grid id images [t, b, canvas, canvas, 3] of real 8x8 GoToObj grids (episodes 0 .. t*b-1),
    padded to the canvas."""
    import numpy as np

    from jaxhrl.env import envs

    env = envs.make_env("BabyAI-GoToObj-v0")
    images = []
    for i in range(t * b):
        envs.quiet_reset(env, i)
        images.append(envs.grid_image(env, canvas))
    return np.stack(images).reshape(t, b, canvas, canvas, 3)


def _no_constant(name):
    raise ValueError(f"{name} is not JSON")


def last_line(stdout: str) -> dict:
    """A program's last stdout line, parsed as strict JSON: NaN and Infinity are refused."""
    import json

    return json.loads(stdout.strip().splitlines()[-1], parse_constant=_no_constant)


def oracle_choices_along_bot_play(env, steps: int = 300):
    """(distinct consecutive bot-oracle choices, final reward) while the stock BabyAI bot plays
    ``env``'s mission from its current state (reward 0 if it has not finished in ``steps``)."""
    from minigrid.utils.baby_ai_bot import BabyAIBot

    from jaxhrl.teachers import bot as bot_oracle

    bot, seen = BabyAIBot(env), []
    for _ in range(steps):
        choice = bot_oracle.bot_choice(env)
        if choice is not None and (not seen or seen[-1] != choice):
            seen.append(choice)
        _, reward, terminated, truncated, _ = env.step(bot.replan())
        if terminated or truncated:
            return seen, reward
    return seen, 0.0
