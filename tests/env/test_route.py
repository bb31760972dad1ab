import numpy as np
import pytest
from minigrid.core.world_object import Ball

from support import repeated_colour_unlock_levels

from jaxhrl.env import envs, grammar, route, verifiers
from jaxhrl.env.reachability import achievable_goals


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


def _blocked(env, choice) -> bool:
    """No route through free cells to the goal's object: an object stands in the way."""
    grid = env.unwrapped.grid.encode()
    kind = (route.OBJECT_TO_IDX[choice.type], route.COLOR_TO_IDX[choice.color])
    targets = (grid[..., 0] == kind[0]) & (grid[..., 1] == kind[1])
    return route.route_distances(grid, targets, None)[tuple(env.unwrapped.agent_pos)] == route.UNREACHABLE


def test_route_expert_clears_unblockpickups_blocked_doors():
    # Training seeds of the test level, among them doors blocked on one side and on both sides
    # (1008: an object before and after the door; a drop back into the doorway would loop).
    env = envs.make_env("BabyAI-UnblockPickup-v0")
    blocked = 0
    for seed in range(1000, 1024):
        envs.quiet_reset(env, seed)
        choice = grammar.CHOICES[route.goal_of(env)]
        if _blocked(env, choice):  # a goal the skills are commanded to reach, all the same
            blocked += 1
            assert route.goal_of(env) in achievable_goals(env, "pickup"), seed
        assert play(env, route.goal_of(env), steps=256), seed
    assert blocked >= 4  # the case this test is about occurred


def test_a_dropped_object_never_goes_back_into_the_way():
    grid = np.zeros((7, 5, 3), np.uint8)
    grid[..., 0] = route.EMPTY
    grid[[0, 6], :, 0] = grid[:, [0, 4], 0] = 2  # walls
    grid[3, :, 0] = 2  # a wall with a doorway at (3, 2)
    grid[3, 2] = (route.DOOR, 1, route.DOOR_OPEN)
    grid[5, 2] = (6, 0, 0)  # the red ball to pick up, beyond the doorway
    goal = grammar.index("pickup", "red", "ball")
    # Holding the object just lifted from the doorway's approach (2, 2), facing it: not there.
    action = route.action(grid, (1, 2), 0, (7, 4), goal)
    assert action in (route.LEFT, route.RIGHT)
    grid[2, 2] = (7, 4, 0)  # the yellow box still in the way, hands empty: lift it
    assert route.action(grid, (1, 2), 0, None, goal) == route.PICKUP
