import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import TINY_NET, VIEW
from support import grid_images

from jaxhrl.nets.actor_critic import ActorCritic, GoalEncoder, ResetLSTM
from jaxhrl.nets.layers import Conv2x2, max_pool2


def test_conv2x2_patches_equal_a_valid_convolution():
    x = jax.random.normal(jax.random.key(0), (2, 11, 11, 5))
    conv = Conv2x2(7)
    params = conv.init(jax.random.key(1), x)
    kernel = params["params"]["Dense_0"]["kernel"].reshape(2, 2, 5, 7)  # (dx, dy) order of the slices
    expected = jax.lax.conv_general_dilated(
        x, kernel, (1, 1), "VALID", dimension_numbers=("NHWC", "HWIO", "NHWC")
    ) + params["params"]["Dense_0"]["bias"]
    chex.assert_trees_all_close(conv.apply(params, x), expected, atol=1e-5)


def test_max_pool_floors_odd_sizes():
    x = jnp.arange(2 * 5 * 5 * 1, dtype=jnp.float32).reshape(2, 5, 5, 1)
    out = max_pool2(x)
    assert out.shape == (2, 2, 2, 1)
    assert out[0, 0, 0, 0] == x[0, :2, :2].max()


def test_goal_encoder_ignores_padding_length():
    enc = GoalEncoder(TINY_NET)
    tokens = jnp.array([[5, 6, 7, 0, 0, 0, 0, 0]], jnp.int32)
    params = enc.init(jax.random.key(0), tokens, tokens != 0)
    long = jnp.pad(tokens, ((0, 0), (0, 24)))
    chex.assert_trees_all_close(enc.apply(params, tokens, tokens != 0), enc.apply(params, long, long != 0),
                                atol=1e-6)


def _unroll_inputs(t=6, b=3, seed=0):
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 3, (t, b, VIEW, VIEW, 3)).astype(np.uint8)
    tokens = rng.integers(2, 20, (b, 5)).astype(np.int32)
    goal_index = np.tile(np.arange(b, dtype=np.int32), (t, 1))
    return image, tokens, tokens != 0, goal_index


def test_lstm_reset_really_forgets():
    net = ActorCritic(TINY_NET)
    image, tokens, mask, goal_index = _unroll_inputs()
    carry = ResetLSTM.initial_carry(3, TINY_NET.memory)
    reset = np.zeros((6, 3), bool)
    reset[3] = True  # an episode starts at t = 3
    params = net.init(jax.random.key(0), carry, image, tokens, mask, goal_index, reset)
    other = image.copy()
    other[:3] = np.random.default_rng(1).integers(0, 3, other[:3].shape)  # change only t < 3
    noisy_carry = jax.tree.map(lambda c: c + 1.0, carry)
    _, logits_a, value_a = net.apply(params, carry, image, tokens, mask, goal_index, reset)
    _, logits_b, value_b = net.apply(params, noisy_carry, other, tokens, mask, goal_index, reset)
    chex.assert_trees_all_close(logits_a[3:], logits_b[3:], atol=1e-6)
    chex.assert_trees_all_close(value_a[3:], value_b[3:], atol=1e-6)
    assert not np.allclose(logits_a[:3], logits_b[:3])  # before the reset the inputs did matter


def test_unrolling_in_one_call_equals_step_by_step():
    net = ActorCritic(TINY_NET)
    image, tokens, mask, goal_index = _unroll_inputs()
    carry = ResetLSTM.initial_carry(3, TINY_NET.memory)
    reset = np.zeros((6, 3), bool)
    reset[0] = reset[4, 1] = True
    params = net.init(jax.random.key(0), carry, image, tokens, mask, goal_index, reset)
    _, logits, _ = net.apply(params, carry, image, tokens, mask, goal_index, reset)
    step_carry, steps = carry, []
    for t in range(6):
        step_carry, lt, _ = net.apply(params, step_carry, image[t:t + 1], tokens, mask, goal_index[t:t + 1],
                                      reset[t:t + 1])
        steps.append(lt[0])
    chex.assert_trees_all_close(logits, jnp.stack(steps), atol=1e-5)


@pytest.mark.parametrize("view", [7, 11])
def test_parameter_count_and_output_shapes(view):
    net = ActorCritic()
    carry = ResetLSTM.initial_carry(2, net.cfg.memory)
    image = np.zeros((4, 2, view, view, 3), np.uint8)
    tokens = np.ones((3, 8), np.int32)
    params = net.init(jax.random.key(0), carry, image, tokens, tokens != 0, np.zeros((4, 2), np.int32),
                      np.zeros((4, 2), bool))
    new_carry, logits, value = net.apply(params, carry, image, tokens, tokens != 0,
                                         np.zeros((4, 2), np.int32), np.zeros((4, 2), bool))
    chex.assert_shape(logits, (4, 2, 7))
    chex.assert_shape(value, (4, 2))
    chex.assert_trees_all_equal_shapes(new_carry, carry)


def test_film_conditions_the_memory_on_the_goal_and_off_keeps_the_basic_model():
    import dataclasses

    carry = ResetLSTM.initial_carry(1, TINY_NET.memory)
    image = np.random.default_rng(0).integers(0, 6, (3, 1, VIEW, VIEW, 3)).astype(np.uint8)
    tokens = np.array([[2, 3, 4, 5], [2, 3, 4, 6]], np.int32)
    args = (tokens, tokens != 0)
    memories = {}
    for film in (False, True):
        net = ActorCritic(dataclasses.replace(TINY_NET, film=film))
        params = net.init(jax.random.key(0), carry, image, *args, np.zeros((3, 1), np.int32), np.zeros((3, 1), bool))
        assert ("film" in str(jax.tree_util.tree_structure(params))) == film
        memories[film] = [net.apply(params, carry, image, *args, np.full((3, 1), g, np.int32),
                                    np.zeros((3, 1), bool))[0] for g in (0, 1)]
    # The LSTM state after 3 frames depends on the goal with FiLM, and not without it
    chex.assert_trees_all_close(memories[False][0], memories[False][1])
    assert not np.allclose(memories[True][0][1], memories[True][1][1])


def test_hoisted_lstm_equals_flax_optimized_lstm_cell_with_its_parameters():
    import flax.linen as nn

    t, b, d, m = 5, 3, 9, 8
    rng = np.random.default_rng(0)
    x = rng.normal(size=(t, b, d)).astype(np.float32)
    reset = rng.random((t, b)) < 0.3
    lstm = ResetLSTM(m)
    carry = jax.tree.map(lambda c: c + 0.5, ResetLSTM.initial_carry(b, m))
    params = lstm.init(jax.random.key(0), carry, (x, reset))
    cell = nn.OptimizedLSTMCell(m)
    cell_params = {"params": params["params"]["OptimizedLSTMCell_0"]}  # same names and shapes
    chex.assert_trees_all_equal_shapes(cell_params, cell.init(jax.random.key(0), carry, x[0]))
    expected_carry, expected = carry, []
    for step in range(t):
        expected_carry = jax.tree.map(lambda c: jnp.where(reset[step][:, None], 0.0, c), expected_carry)
        expected_carry, h = cell.apply(cell_params, expected_carry, x[step])
        expected.append(h)
    out_carry, out = lstm.apply(params, carry, (x, reset))
    chex.assert_trees_all_close(out, jnp.stack(expected), atol=1e-5)
    chex.assert_trees_all_close(out_carry, expected_carry, atol=1e-5)


def test_grid_network_without_memory_passes_an_empty_carry_and_reads_the_agents_heading():
    from jaxhrl.env import envs
    from jaxhrl.nets.grid_encoder import GridEncoder
    from jaxhrl.nets.layers import NetworkConfig

    cfg = NetworkConfig(arch="grid", memory=0, conv=(8, 8, 8), channels=8, goal=16, word_embed=8, head=16,
                        state_ids=envs.GRID_STATE_IDS)
    net = ActorCritic(cfg)
    image = grid_images(t=3)
    carry = ResetLSTM.initial_carry(2, 0)
    tokens = np.array([[2, 3, 4, 5], [2, 3, 4, 6]], np.int32)
    args = (tokens, tokens != 0, np.zeros((3, 2), np.int32), np.zeros((3, 2), bool))
    params = net.init(jax.random.key(0), carry, image, *args)
    assert "OptimizedLSTMCell_0" not in params["params"]
    new_carry, logits, value = net.apply(params, carry, image, *args)
    chex.assert_shape(logits, (3, 2, 7))
    chex.assert_shape(value, (3, 2))
    chex.assert_trees_all_equal_shapes(new_carry, carry)
    # Frame-wise: with no memory, a frame's output does not depend on the frames before it.
    _, alone, _ = net.apply(params, carry, image[2:], tokens, tokens != 0, np.zeros((1, 2), np.int32),
                            np.zeros((1, 2), bool))
    chex.assert_trees_all_close(alone[0], logits[2], atol=1e-5)
    # The encoder's last features are the one-hot heading of the agent, read from its cell.
    enc = GridEncoder(cfg)
    frames, goal = image.reshape(6, 10, 10, 3), np.zeros((6, 16), np.float32)
    p = enc.init(jax.random.key(1), frames, goal)
    feats, plan = enc.apply(p, frames, goal)
    assert plan is None
    agent = frames[..., 0] == 10
    directions = (frames[..., 2] % 4 * agent).sum(axis=(1, 2))
    np.testing.assert_array_equal(np.argmax(feats[:, -4:], -1), directions)


def test_egocentric_window_is_centred_on_the_agent_and_turns_with_it():
    from jaxhrl.nets.grid_encoder import agent_cell, egocentric_window

    grid = np.zeros((1, 9, 9, 3), np.uint8)
    grid[..., 0] = 1  # empty
    grid[0, 4, 4] = (10, 0, 0)  # the agent at the centre, facing +x
    grid[0, 6, 4] = (6, 0, 0)  # a red ball two cells ahead of it
    grid[0, 4, 3] = (5, 1, 0)  # a green key on its left (-y is left when facing +x)
    for heading in range(4):
        turned = np.rot90(grid[0], k=heading).copy()  # the same scene turned with the agent: +x to +y, ...
        turned[..., 2] = np.where(turned[..., 0] == 10, heading, turned[..., 2])
        x, y, direction = agent_cell(jnp.asarray(turned[None]))
        win = np.asarray(egocentric_window(jnp.asarray(turned[None]), x, y, direction, 2)[0])
        assert int(direction[0]) == heading
        assert tuple(win[2, 2]) == (10, 0, heading)  # (u, v) = (0, 0): the agent
        assert tuple(win[2, 4]) == (6, 0, 0)  # v = +2: two cells ahead
        assert tuple(win[1, 2]) == (5, 1, 0)  # u = -1: one to its left
    # Cells beyond the grid read as 0 ("unseen").
    corner = np.zeros((1, 5, 5, 3), np.uint8)
    corner[..., 0] = 1
    corner[0, 1, 1] = (10, 0, 3)
    win = egocentric_window(jnp.asarray(corner), *agent_cell(jnp.asarray(corner)), 3)
    assert (np.asarray(win)[0, ..., 0] == 0).any()
