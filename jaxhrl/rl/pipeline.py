"""The collect/update cycle, sequential or overlapped on two cores.

Sequential (on-policy): collect a rollout with the current parameters, update, repeat.

Overlapped (``overlap=True``): while the jitted update of rollout k runs in a worker thread (XLA
releases the GIL), the host collects rollout k+1 with the parameters that produced rollout k.
Each update therefore learns from data of a policy one update old: PPO's ratio is taken against
that behaviour policy, so this is slightly off-policy, the way IMPALA-style actor/learner
pipelines are. ``benchmarks/throughput.py`` measures what it buys in frames/s (docs/results.md); it is a flag,
off by default.
"""

from __future__ import annotations

import concurrent.futures

import jax
import jax.numpy as jnp


def training_steps(state, collector, update, key_for_update, overlap: bool = False):
    """Yields ``(state, metrics)`` after each update, forever; the caller decides when to stop.

    ``key_for_update(i)`` gives the PRNG key of update i (counted from this call).
    """
    rollout = collector.collect(state.params)
    i = 0
    if not overlap:
        while True:
            state, metrics = update(state, rollout, key_for_update(i))
            i += 1
            yield state, metrics
            rollout = collector.collect(state.params)
    with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="learner") as pool:
        while True:
            acting = jax.tree.map(jnp.copy, state.params)  # own buffers: update donates `state`
            future = pool.submit(lambda s, r, k: jax.block_until_ready(update(s, r, k)),
                                 state, rollout, key_for_update(i))
            rollout = collector.collect(acting)  # one update behind, during the update
            state, metrics = future.result()
            i += 1
            yield state, metrics
