import numpy as np
import pytest
from minigrid.core.world_object import Ball

from support import repeated_colour_unlock_levels

from jaxhrl.env import envs, grammar, route, verifiers


def play(env, choice, steps: int = 128) -> bool:
    cache = route.RouteCache()
    for _ in range(steps):
        if verifiers.achieved(env, choice):
            return True
        a = route.env_action(env, choice, cache=cache)
        assert a >= 0, "no route"
        env.step(a)
    return verifiers.achieved(env, choice)


@pytest.mark.parametrize("skill", grammar.SKILLS)
def test_route_expert_achieves_every_goal_of_the_far_levels(skill):
    env = envs.make_env(f"JaxHRL-{skill.capitalize()}-3x3-N18-L1-Far-T128-v0")
    for seed in range(8):
        envs.quiet_reset(env, seed)
        assert play(env, env.unwrapped.instrs.choice), seed


def test_route_expert_drops_what_it_carries_before_a_pickup_and_is_a_function_of_the_state():
    env = envs.make_env("JaxHRL-Pickup-3x3-N18-L1-Far-T128-v0")
    envs.quiet_reset(env, 3)
    env.unwrapped.carrying = Ball("purple")
    choice = env.unwrapped.instrs.choice
    first = [route.env_action(env, choice) for _ in range(3)]
    assert len(set(first)) == 1  # same state, same action, with or without a cache
    assert first[0] in (route.DROP, route.LEFT, route.RIGHT)
    assert play(env, choice)
    assert env.unwrapped.carrying.color == choice.color and env.unwrapped.carrying.type == choice.type


def test_route_expert_fetches_the_key_before_unlocking():
    env = envs.make_env("JaxHRL-Unlock-3x3-N18-L1-Far-T128-v0")
    envs.quiet_reset(env, 0)
    choice = env.unwrapped.instrs.choice
    carried = []
    cache = route.RouteCache()
    while not verifiers.achieved(env, choice):
        env.step(route.env_action(env, choice, cache=cache))
        carried.append(env.unwrapped.carrying)
        assert len(carried) < 128
    assert any(c is not None and c.type == "key" and c.color == choice.color for c in carried)


def test_no_route_is_no_label():
    grid = np.zeros((5, 5, 3), np.uint8)
    grid[..., 0] = route.EMPTY
    grid[[0, 4], :, 0] = grid[:, [0, 4], 0] = 2  # walls
    grid[2, :, 0] = 2  # a wall splitting the room
    grid[3, 2] = (6, 0, 0)  # a red ball on the far side
    assert route.action(grid, (1, 2), 0, None, grammar.index("goto", "red", "ball")) == -1
    grid[2, 2] = (route.DOOR, 1, route.DOOR_CLOSED)  # a closed door in the wall: toggled when faced
    assert route.action(grid, (1, 2), 0, None, grammar.index("goto", "red", "ball")) == route.TOGGLE
    grid[2, 2, 2] = route.DOOR_LOCKED  # locked, and no green key in hand
    assert route.action(grid, (1, 2), 0, None, grammar.index("goto", "red", "ball")) == -1


def test_unlock_with_a_repeated_door_colour_means_the_locked_door():
    env, found = repeated_colour_unlock_levels()
    for seed, cell in found:
        envs.quiet_reset(env, seed)
        assert play(env, env.unwrapped.instrs.choice, steps=256), seed
        assert env.unwrapped.grid.get(*cell).is_open and tuple(env.unwrapped.front_pos) == cell, seed
