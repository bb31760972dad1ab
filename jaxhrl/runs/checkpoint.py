"""Orbax checkpoints of a train state plus host-side JSON (loop counters, config)."""

from __future__ import annotations

import pathlib

import jax
import orbax.checkpoint as ocp


def _items(state) -> dict:
    """What is saved of a train state: params, optimiser state, step (+ a DQN's target params)."""
    items = {"params": state.params, "opt_state": state.opt_state, "step": state.step}
    if getattr(state, "target_params", None) is not None:
        items["target_params"] = state.target_params
    return items


class Checkpointer:
    """``<dir>/<step>/{state,host}``; saving is synchronous so a kill never leaves half a step."""

    def __init__(self, directory, max_to_keep: int = 3):
        options = ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep, create=True, enable_async_checkpointing=False
        )
        self._manager = ocp.CheckpointManager(pathlib.Path(directory).absolute(), options=options)

    def save(self, step: int, state, host: dict) -> None:
        items = _items(state)
        self._manager.save(step, args=ocp.args.Composite(
            state=ocp.args.StandardSave(items), host=ocp.args.JsonSave(host)))

    def latest_step(self):
        return self._manager.latest_step()

    def all_steps(self) -> list[int]:
        return sorted(self._manager.all_steps())

    def restore(self, like, step=None):
        """Restore into ``like`` (a TrainState): keeps its apply_fn/tx, so nothing recompiles."""
        step = self._manager.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError("no checkpoint to restore")
        target = _items(like)
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
        out = self._manager.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(abstract), host=ocp.args.JsonRestore()))
        return like.replace(**out.state), dict(out.host)

    def restore_params(self, step=None):
        """Only the parameters of a checkpoint, as saved (no train state or optimiser needed)."""
        step = self._manager.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError("no checkpoint to restore")
        out = self._manager.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore()))
        return out.state["params"]

    def close(self) -> None:
        self._manager.close()
