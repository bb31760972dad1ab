"""Orbax checkpoints of a train state plus host-side JSON (loop counters, config).

A checkpoint that cannot be read (cut short, half deleted, edited) raises on restore;
`Checkpointer.restore_params` and the run scaffold then use the newest one that can, with a
warning, and `CheckpointError` says that none can.
"""

from __future__ import annotations

import hashlib
import logging
import pathlib
import shutil
import sys

import jax
import numpy as np
import orbax.checkpoint as ocp


class CheckpointError(RuntimeError):
    """No checkpoint of a folder can be read: one line for the user."""


class _DamageNoise(logging.Filter):
    """Orbax's own log lines about a damaged checkpoint's metadata (some from its background
    threads): the restore's failure is reported, once, by whoever tries it."""

    PREFIXES = ("Failed to json parse Metadata file", "Failed to read Metadata file",
                "Metadata file does not exist")

    def filter(self, record) -> bool:
        return not (isinstance(record.msg, str) and record.msg.startswith(self.PREFIXES))


def _quiet_unraisable(hook):
    def quiet(unraisable):
        # After a failed read, tensorstore completes the other reads of the same restore on its
        # own threads and hands them to the asyncio loop orbax has already closed: harmless, but
        # each prints a traceback. Only those are dropped.
        if isinstance(unraisable.exc_value, RuntimeError) and "Event loop is closed" in str(unraisable.exc_value):
            return
        hook(unraisable)

    return quiet


logging.getLogger("absl").addFilter(_DamageNoise())
sys.unraisablehook = _quiet_unraisable(sys.unraisablehook)


def describe(err: Exception) -> str:
    """A one-line reason for an unreadable checkpoint or file."""
    text = str(err).splitlines()[0] if str(err) else ""
    return f"{type(err).__name__}: {text[:160]}" if text else type(err).__name__


COMPANION = "companion_"  # key prefix of a saved tuple's companion states


def _items(state) -> dict:
    """What is saved of a train state: params, optimiser state, step (+ a DQN's target params).
    A tuple (main, *companions) saves the main state as one alone, so that its params are what
    `restore_params` reads, and each companion (e.g. the planner's advisor) under its own key."""
    if isinstance(state, tuple):
        main, *companions = state
        return _items(main) | {f"{COMPANION}{i}": _items(c) for i, c in enumerate(companions)}
    items = {"params": state.params, "opt_state": state.opt_state, "step": state.step}
    if getattr(state, "target_params", None) is not None:
        items["target_params"] = state.target_params
    return items


def _replace(like, restored: dict):
    if isinstance(like, tuple):
        main, *companions = like
        own = {k: v for k, v in restored.items() if not k.startswith(COMPANION)}
        return (main.replace(**own), *(c.replace(**restored[f"{COMPANION}{i}"]) for i, c in enumerate(companions)))
    return like.replace(**restored)


# The host key `ship_skill` writes beside a parameters-only checkpoint: the run it was copied from.
SHIPPED_FROM = "shipped_from"
# The host key holding the checksum of the saved arrays: orbax reads flipped bytes back without
# complaint (a NaN in the parameters then spoils every later update), so restores compare it.
CHECKSUM = "checksum"


def checksum(tree) -> str:
    """A digest of every array of ``tree`` (dtype, shape, bytes), independent of the containers
    holding them: a restore without a target returns plain dicts and lists where the saved state
    had optimiser tuples, with the same arrays."""
    digests = []
    for leaf in jax.tree.leaves(tree):
        if isinstance(leaf, jax.Array) and jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        array = np.ascontiguousarray(np.asarray(leaf))
        head = f"{array.dtype.str}{array.shape}".encode()
        digests.append(hashlib.blake2b(head + array.tobytes(), digest_size=16).digest())
    return hashlib.blake2b(b"".join(sorted(digests)), digest_size=16).hexdigest()


def verify(tree, host: dict, step, directory) -> None:
    """Raise CheckpointError if ``host`` holds a checksum that ``tree`` does not match (a
    checkpoint saved before checksums were kept has none, and is trusted as before)."""
    want = host.get(CHECKSUM)
    if want is not None and checksum(tree) != want:
        raise CheckpointError(f"checkpoint {directory / str(step)} fails its checksum (its arrays changed "
                              "after they were saved)")


class Checkpointer:
    """``<dir>/<step>/{state,host}``; saving is synchronous so a kill never leaves half a step."""

    def __init__(self, directory, max_to_keep: int = 3):
        # cleanup_tmp_directories: a save cut short by a kill leaves a temporary folder; drop it.
        options = ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep, create=True, enable_async_checkpointing=False,
            cleanup_tmp_directories=True,
        )
        self.directory = pathlib.Path(directory).absolute()
        self._manager = ocp.CheckpointManager(self.directory, options=options)

    def save(self, step: int, state, host: dict) -> None:
        items = _items(state)
        self._manager.save(step, args=ocp.args.Composite(
            state=ocp.args.StandardSave(items), host=ocp.args.JsonSave({**host, CHECKSUM: checksum(items)})))

    def save_params(self, step: int, params, host: dict) -> None:
        """A checkpoint of the parameters alone (what a frozen skill needs): `restore_params` and
        warm starts read it; `restore` cannot resume a run from it (no optimiser state)."""
        items = {"params": params}
        self._manager.save(step, args=ocp.args.Composite(
            state=ocp.args.StandardSave(items), host=ocp.args.JsonSave({**host, CHECKSUM: checksum(items)})))

    def latest_step(self):
        return self._manager.latest_step()

    def all_steps(self) -> list[int]:
        return sorted(self._manager.all_steps())

    def restore(self, like, step=None):
        """Restore into ``like`` (a TrainState, or a tuple of them as `_items` saves it): keeps
        their apply_fn/tx, so nothing recompiles."""
        step = self._manager.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError("no checkpoint to restore")
        target = _items(like)
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
        out = self._manager.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(abstract), host=ocp.args.JsonRestore()))
        host = dict(out.host)
        verify(out.state, host, step, self.directory)
        host.pop(CHECKSUM, None)
        return _replace(like, out.state), host

    def restore_params(self, step=None):
        """Only the parameters of a checkpoint, as saved (no train state or optimiser needed).
        Without ``step``: the newest checkpoint that can be read (a warning names any newer one
        that cannot); CheckpointError if none can, FileNotFoundError if there is none."""
        return self.restore_params_and_step(step)[0]

    def restore_params_and_step(self, step=None, companion: int | None = None):
        """(params, step) of `restore_params`: which checkpoint it read. ``companion`` i: the
        params of a saved tuple's i-th companion state instead of the main state's."""
        steps = [step] if step is not None else self.all_steps()[::-1]
        if not steps:
            raise FileNotFoundError(f"no checkpoint in {self.directory}")
        reasons = []
        for s in steps:
            try:
                out = self._manager.restore(s, args=ocp.args.Composite(
                    state=ocp.args.StandardRestore(), host=ocp.args.JsonRestore()))
                verify(out.state, dict(out.host), s, self.directory)
                params = (out.state if companion is None else out.state[f"{COMPANION}{companion}"])["params"]
            except Exception as err:  # noqa: BLE001 - any damage: try the next older checkpoint
                reasons.append(f"checkpoint {self.directory / str(s)} is unreadable ({describe(err)})")
                continue
            for reason in reasons:
                print(f"warning: {reason}; using checkpoint {s}", file=sys.stderr)
            return params, s
        raise CheckpointError(reasons[0] if len(reasons) == 1 else
                              f"no checkpoint in {self.directory} can be read (newest: {reasons[0]})")

    def restore_host(self, step: int) -> dict:
        """The host dict saved with checkpoint ``step`` (frames, counters, metrics line)."""
        out = self._manager.restore(step, args=ocp.args.Composite(host=ocp.args.JsonRestore()))
        host = dict(out.host)
        host.pop(CHECKSUM, None)
        return host

    def set_aside(self, step: int, folder) -> pathlib.Path:
        """Move checkpoint ``step`` into ``folder`` (out of the way of later saves: orbax skips a save
        at or below an existing step) and forget it."""
        folder = pathlib.Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        dest = folder / f"checkpoint-{step}"
        if dest.exists():
            shutil.rmtree(dest)
        shutil.move(str(self.directory / str(step)), dest)
        self._manager.reload()
        return dest

    def close(self) -> None:
        self._manager.close()
