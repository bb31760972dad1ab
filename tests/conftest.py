import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

# Tests build the same jitted functions again and again (a new jit wrapper per test compiles
# anew); XLA's persistent cache turns the repeats into cache hits. Kept beside pytest's own cache.
jax.config.update("jax_compilation_cache_dir", str(pathlib.Path(__file__).parents[1] / ".pytest_cache" / "jax"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)

from jaxhrl.nets.actor_critic import ActorCritic, NetworkConfig
from jaxhrl.rl import agent

TINY_NET = NetworkConfig(id_embed=4, conv=(4, 8, 8), memory=16, word_embed=8, goal=16, head=16)
VIEW = 7


def random_rollout(seed: int, t: int = 8, n: int = 4, recurrence: int = 4, memory: int = 16) -> agent.Rollout:
    """A random but well-formed Rollout (numpy), row 0 of env 0 terminal."""
    rng = np.random.default_rng(seed)
    c = t // recurrence
    u, length = 4, 8
    tokens = rng.integers(2, 20, (u, length)).astype(np.int32)
    mask = np.arange(length)[None] < rng.integers(1, length + 1, (u, 1))
    tokens = np.where(mask, tokens, 0)
    done = (rng.random((t, n)) < 0.2).astype(np.float32)
    done[0, 0] = 1.0
    reset = np.concatenate([np.ones((1, n), bool), done[:-1] > 0], 0)
    return agent.Rollout(
        image=rng.integers(0, 3, (t, n, VIEW, VIEW, 3)).astype(np.uint8),
        goal_index=rng.integers(0, u, (t, n)).astype(np.int32),
        reset=reset,
        action=rng.integers(0, 7, (t, n)).astype(np.int32),
        log_prob=np.full((t, n), np.log(1 / 7), np.float32),
        value=rng.normal(size=(t, n)).astype(np.float32),
        reward=rng.random((t, n)).astype(np.float32) * done,
        done=done,
        carry=(rng.normal(size=(c, n, memory)).astype(np.float32),
               rng.normal(size=(c, n, memory)).astype(np.float32)),
        goal_tokens=tokens,
        goal_mask=mask,
        last_value=rng.normal(size=n).astype(np.float32),
    )


@pytest.fixture(scope="module")
def tiny_network():
    return ActorCritic(TINY_NET)


def copy_state(state):
    """A fresh copy with its own buffers (the updates donate their state argument)."""
    return jax.tree.map(lambda x: jnp.copy(x) if isinstance(x, jax.Array) else x, state)
