"""The learned route planner (--net.plan-steps): its relaxation is a shortest-route distance, its
readout is egocentric, and a warm start from a network without it acts exactly as before."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from support import grid_images

from jaxhrl.env import envs, route
from jaxhrl.nets.actor_critic import ActorCritic, NetworkConfig, ResetLSTM
from jaxhrl.nets.grid_encoder import window_offsets
from jaxhrl.nets import route_planner
from jaxhrl.nets.route_planner import egocentric_readout, relax
from jaxhrl.skills.training import with_added_modules


def _costs_of_a_real_grid(seed: int):
    """(end, enter) [1, W, H, 1] with unit steps on free cells, walls at a prohibitive cost, the
    goal object's cell at end 0; and the env and goal cell."""
    env = envs.make_env("BabyAI-GoToObj-v0")
    envs.quiet_reset(env, seed)
    u = env.unwrapped
    goal = next((x, y) for x in range(u.width) for y in range(u.height)
                if u.grid.get(x, y) is not None and u.grid.get(x, y).type != "wall")
    free = np.array([[u.grid.get(x, y) is None for y in range(u.height)] for x in range(u.width)])
    enter = np.where(free, 1.0, 1e3).astype(np.float32)[None, ..., None]
    end = np.full_like(enter, 1e3)
    end[0, goal[0], goal[1], 0] = 0.0
    return env, goal, free, end, enter


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_relaxation_is_the_shortest_route_distance(seed):
    env, goal, free, end, enter = _costs_of_a_real_grid(seed)
    dist = np.asarray(relax(jnp.asarray(end), jnp.asarray(enter), steps=64))[0, ..., 0]
    # Breadth-first search over free cells from the goal's neighbours (the goal cell is entered last).
    expected = np.full(free.shape, np.inf)
    expected[goal] = 0
    frontier = [goal]
    while frontier:
        nxt = []
        for x, y in frontier:
            for dx, dy in route.DIRECTIONS:
                cx, cy = x + dx, y + dy
                if free[cx, cy] and expected[cx, cy] == np.inf:
                    expected[cx, cy] = expected[x, y] + 1
                    nxt.append((cx, cy))
        frontier = nxt
    reached = np.isfinite(expected)
    np.testing.assert_allclose(dist[reached], expected[reached])
    assert (dist[free & ~reached] >= 1e3 - 1e-3).all()


def test_fewer_relaxations_leave_far_cells_at_their_end_cost():
    _, goal, free, end, enter = _costs_of_a_real_grid(0)
    dist = np.asarray(relax(jnp.asarray(end), jnp.asarray(enter), steps=2))[0, ..., 0]
    near = np.abs(np.indices(free.shape) - np.array(goal)[:, None, None]).sum(0)
    assert (dist[free & (near > 2)] == 1e3).all()


def test_readout_is_relative_to_the_agent_and_turns_with_it():
    dist = jnp.arange(49, dtype=jnp.float32).reshape(1, 7, 7, 1)  # dist = 7 x + y
    agent = jnp.array([[3, 3]])
    for heading, (fx, fy) in enumerate(route.DIRECTIONS):
        offsets = jnp.asarray(window_offsets(1))[jnp.array([heading])]
        out = np.asarray(egocentric_readout(dist, agent, offsets))[0, ..., 0]
        assert out[1, 1] == 0  # the agent's own cell
        assert out[1, 2] == 7 * fx + fy  # the cell ahead
    facing_east = jnp.asarray(window_offsets(1))[jnp.array([0])]
    corner = np.asarray(egocentric_readout(dist, jnp.array([[0, 0]]), facing_east))
    assert (corner[0, :, 0, 0] == 0).all()  # behind the agent lies outside the grid: 0


def _grid_inputs(t=2, b=2):
    tokens = np.array([[2, 3, 4, 5], [2, 3, 4, 6]], np.int32)
    return grid_images(t, b), (tokens, tokens != 0, np.zeros((t, b), np.int32), np.zeros((t, b), bool))


def test_a_planner_added_to_a_warm_start_changes_nothing_until_it_learns():
    base = NetworkConfig(arch="grid", memory=0, conv=(8, 8, 8), channels=8, goal=16, word_embed=8, head=16,
                         state_ids=envs.GRID_STATE_IDS)
    planned = NetworkConfig(**{**base.__dict__, "plan_steps": 12})
    image, args = _grid_inputs()
    carry = ResetLSTM.initial_carry(2, 0)
    old = ActorCritic(base).init(jax.random.key(0), carry, image, *args)
    fresh = ActorCritic(planned).init(jax.random.key(1), carry, image, *args)
    assert "RoutePlanner_0" in fresh["params"]["GridEncoder_0"] and "torso_plan" in fresh["params"]
    merged = with_added_modules(fresh, old)
    chex.assert_trees_all_close(ActorCritic(planned).apply(merged, carry, image, *args)[1:],
                                ActorCritic(base).apply(old, carry, image, *args)[1:], atol=1e-6)
    # It can learn: the logits' gradient reaches the planner's parameters once torso_plan is not 0.
    merged["params"]["torso_plan"]["kernel"] = jnp.ones_like(merged["params"]["torso_plan"]["kernel"])
    grads = jax.grad(lambda p: ActorCritic(planned).apply(p, carry, image, *args)[1].sum())(merged)
    planner = grads["params"]["GridEncoder_0"]["RoutePlanner_0"]
    assert all(float(jnp.abs(g).sum()) > 0 for g in jax.tree.leaves(planner))
    chex.assert_shape(ActorCritic(planned).apply(merged, carry, image, *args)[1], (2, 2, 7))
    with pytest.raises(ValueError, match="do not fit"):
        with_added_modules(old, fresh)  # dropping modules is no warm start


def test_the_warm_start_check_knows_every_route_planner_field():
    import dataclasses

    from jaxhrl.programs.skills import PLAN_FIELDS

    planner_fields = {f.name for f in dataclasses.fields(NetworkConfig) if f.name.startswith("plan_")}
    assert set(PLAN_FIELDS) == planner_fields  # a new planner option must be copied by check_warm_start too


def test_the_acting_readout_gathers_what_the_product_picks():
    rng = np.random.default_rng(1)
    dist = jnp.asarray(rng.uniform(0.0, 5.0, (3, 9, 9, 4)), jnp.float32)
    agent = jnp.asarray([[0, 0], [4, 4], [8, 3]])
    offsets = jnp.asarray(window_offsets(2))[jnp.asarray([0, 1, 3])]
    np.testing.assert_array_equal(np.asarray(route_planner.egocentric_readout(dist, agent, offsets, acting=True)),
                                  np.asarray(route_planner.egocentric_readout(dist, agent, offsets)))
