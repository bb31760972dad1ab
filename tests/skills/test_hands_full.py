"""The shipped pickup and unlock skills, told to act while the agent already carries something,
put it down first, on a cell that blocks no doorway, and then do what they were told."""

import jax
import numpy as np
import pytest
from minigrid.core.world_object import Ball, Door

from jaxhrl.env import envs, grammar
from jaxhrl.env.vecenv import VecEnv
from jaxhrl.skills.frozen import load_skills

EPISODES = 8  # held-out far-level episodes per skill
STEPS = 128  # the far level's time limit
NEIGHBOURS = ((1, 0), (-1, 0), (0, 1), (0, -1))


def _beside_a_door(u, x: int, y: int) -> bool:
    return any(isinstance(u.grid.get(x + dx, y + dy), Door) for dx, dy in NEIGHBOURS)


@pytest.fixture(scope="module")
def skills():
    return load_skills()


@pytest.mark.parametrize("skill", ["pickup", "unlock"])
def test_a_skill_with_full_hands_puts_the_object_down_out_of_the_way_first(skills, skill):
    vec = VecEnv(f"JaxHRL-{skill.capitalize()}-3x3-N18-L1-Far-T128-v0", EPISODES, lambda i, e: envs.eval_seed(i),
                 skills.view, fast=False, obs=skills.obs)
    vec.reset()
    for i, env in enumerate(vec.envs):  # a ball in hand, of another colour than the goal's (so not the goal itself)
        goal = env.unwrapped.instrs.choice
        env.unwrapped.carrying = Ball(next(c for c in ("purple", "grey", "yellow", "blue") if c != goal.color))
        vec._image[i] = envs.grid_image(env, vec.view_size)  # the skill sees what it carries
    choices = np.array([grammar.CHOICES.index(env.unwrapped.instrs.choice) for env in vec.envs], np.int32)
    carry, key, reset = skills.initial_carry(EPISODES), jax.random.key(0), np.ones(EPISODES, bool)
    obs, ended, success = vec._snapshot(), np.zeros(EPISODES, bool), np.zeros(EPISODES, bool)
    dropped, in_the_way = np.zeros(EPISODES, bool), np.zeros(EPISODES, bool)
    for _ in range(STEPS):
        action, carry, key = skills.act(skills.params, carry, obs.image, choices, reset, key, False)
        action, reset = np.asarray(action), np.zeros(EPISODES, bool)
        for i, env in enumerate(vec.envs):
            u = env.unwrapped
            if not ended[i] and not dropped[i] and action[i] == u.actions.drop and isinstance(u.carrying, Ball):
                dropped[i] = True
                in_the_way[i] = _beside_a_door(u, *u.front_pos)
        step = vec.step(action)
        for i in np.flatnonzero((step.terminated | step.truncated) & ~ended):
            ended[i], success[i] = True, envs.success(step.reward[i], step.terminated[i])
        obs = step.obs
        if ended.all():
            break
    assert success.sum() >= EPISODES - 2, success  # 8 of 8 for both shipped skills when written
    assert dropped[success].all()  # every success put the ball down first: none was done holding it
    assert not in_the_way.any()  # and never beside a door, where it would block the doorway
