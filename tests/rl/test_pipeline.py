from typing import NamedTuple

import jax.numpy as jnp
import pytest

from jaxhrl.rl.pipeline import training_steps


class FakeState(NamedTuple):
    params: jnp.ndarray


class FakeCollector:
    """Records the parameter version each rollout was collected with."""

    def __init__(self):
        self.versions = []

    def collect(self, params):
        self.versions.append(int(params))
        return int(params)


def fake_update(state, rollout, key):
    return FakeState(state.params + 1), {"rollout_version": jnp.asarray(rollout)}


@pytest.mark.parametrize("overlap", [False, True])
def test_policy_lag_is_zero_sequential_and_one_overlapped(overlap):
    collector = FakeCollector()
    steps = training_steps(FakeState(jnp.asarray(0)), collector, fake_update, lambda i: i, overlap=overlap)
    used = [int(next(steps)[1]["rollout_version"]) for _ in range(5)]
    # update k (k = 0..4) starts from parameters version k
    if overlap:
        assert used == [0, 0, 1, 2, 3]  # rollout k+1 is collected while update k runs
    else:
        assert used == [0, 1, 2, 3, 4]
