"""One training run's folder, shared by every trainer (skills, flat baselines, planner).

A run folder holds ``config.json``, ``checkpoints/<frames>/`` (orbax: train state + host JSON),
``metrics.jsonl``, ``tensorboard/`` and, for a trainer with host-side state too large for the
host JSON (the planner's replay), ``<sidecar>/<frames>.npz`` beside each checkpoint.

A log interval is saved as one unit, with the checkpoint as its commit point:

1. the sidecar file (written to a temporary name, then renamed),
2. the checkpoint (orbax writes it to a temporary folder and renames it when complete); its host
   JSON also holds the interval's metrics line,
3. the metrics line, appended to metrics.jsonl, and the TensorBoard scalars,
4. sidecar files whose checkpoint orbax has dropped are deleted.

A kill anywhere leaves the newest complete checkpoint as the state to resume from. ``--resume``
restores it and loads the sidecar of the same step; if either cannot be read (or the sidecar does
not match the checkpoint), it says so, moves both into ``<run>/damaged/`` (a later save of the
same step would otherwise be skipped by orbax) and tries the next older checkpoint. It then cuts
metrics.jsonl back to the lines logged before that step and re-appends the step's own line from
the checkpoint (so no line is lost or repeated); a line the file lacks (damaged, or the file
deleted) is restored from the older checkpoints kept, which hold theirs. It tells TensorBoard to
purge the steps from the resumed one on and logs that line again. A checkpoint's arrays carry a
checksum, so flipped bytes make it damaged like any other. Checkpoints are numbered by frames, which grow with every log
interval, so every interval is saved. A resumed run with no checkpoint yet starts afresh (its
metrics.jsonl emptied).
"""

from __future__ import annotations

import pathlib
import sys

import tqdm

from jaxhrl.runs import config as run_config
from jaxhrl.runs.checkpoint import SHIPPED_FROM, Checkpointer, describe
from jaxhrl.runs.metrics import MetricsWriter, finite, last_line


class RunError(RuntimeError):
    """The run folder cannot be resumed (no intact checkpoint, damaged sidecar): one line for the user."""


class Run:
    """Checkpoints, metrics, progress bar and config.json of ``cfg.run_dir`` (``cfg`` needs
    ``run_dir``, ``frames``, ``resume`` and ``progress``)."""

    def __init__(self, cfg, desc: str, sidecar: str | None = None):
        self.cfg, self.dir, self.sidecar = cfg, pathlib.Path(cfg.run_dir), sidecar
        self.checkpointer = Checkpointer(self.dir / "checkpoints")
        self.writer = None
        self.bar = None
        self.desc = desc

    def start(self, state, host: dict, load_sidecar=None):
        """(state, host, sidecar path or None): restored from the newest intact checkpoint with
        ``cfg.resume``, else the given fresh ones. ``load_sidecar(path, host)`` reads the sidecar
        of the checkpoint being restored and raises if it is damaged or does not match ``host``.
        Writes config.json and opens the logs; raises RunError, having written nothing, if no
        checkpoint can be resumed."""
        step, line, sidecar, saved_lines = None, None, None, {}
        if self.cfg.resume:
            state, host, step = self._restore(state, host, load_sidecar)
            line = host.pop("metrics", None)
            if step is not None and self.sidecar is not None:
                sidecar = self._sidecar_path(step)
            if step is not None:
                saved_lines = self._saved_lines(step)
        if self.sidecar is not None:  # a sidecar file a kill cut short
            for tmp in (self.dir / self.sidecar).glob("*.tmp.npz"):
                tmp.unlink(missing_ok=True)
        run_config.save(self.cfg, self.dir)
        # resumed without a checkpoint: lines a damaged or cut run left behind are dropped
        resume_frames = step if step is not None or not self.cfg.resume else 0
        self.writer = MetricsWriter(self.dir, resume_frames=resume_frames, resume_line=line,
                                    saved_lines=saved_lines)
        self.bar = tqdm.tqdm(total=self.cfg.frames, initial=min(host["frames"], self.cfg.frames), unit="frame",
                             disable=not self.cfg.progress, dynamic_ncols=True, desc=self.desc)
        return state, host, sidecar

    def _restore(self, state, host, load_sidecar):
        steps = self.checkpointer.all_steps()
        damaged = []  # (step, reason), newest first
        for step in reversed(steps):
            try:
                restored, saved = self.checkpointer.restore(state, step)
                if self.sidecar is not None:
                    path = self._sidecar_path(step)
                    if not path.exists():
                        raise FileNotFoundError(f"{path} is missing")
                    if load_sidecar is not None:
                        load_sidecar(path, saved)
            except Exception as err:  # noqa: BLE001 - any damage: try the next older checkpoint
                damaged.append((step, describe(err)))
                continue
            for bad, reason in damaged:  # only once a checkpoint is found: a failed resume moves nothing
                aside = self._set_aside(bad)
                print(f"warning: checkpoint {bad} in {self.dir / 'checkpoints'} cannot be resumed ({reason}); "
                      f"moved to {aside}, resuming from checkpoint {step}", file=sys.stderr)
            return restored, {**host, **saved}, step
        if steps:
            bad, reason = damaged[0]
            if self._shipped(bad):
                raise RunError(f"{self.dir} is a shipped skill: its checkpoint holds the parameters alone "
                               "(no optimiser state), so it cannot be resumed; start a new run from it "
                               f"with --warm-start.run {self.dir}")
            raise RunError(f"no checkpoint in {self.dir / 'checkpoints'} can be resumed "
                           f"(newest, {bad}: {reason})")
        return state, host, None

    def _saved_lines(self, step: int) -> dict[int, dict]:
        """The metrics lines saved with the kept checkpoints before ``step`` (frames -> line): what
        a damaged or deleted metrics.jsonl is rebuilt from."""
        out = {}
        for s in self.checkpointer.all_steps():
            if s < step:
                try:
                    line = self.checkpointer.restore_host(s).get("metrics")
                except Exception:  # noqa: BLE001 - an unreadable host: that line stays as the file has it
                    continue
                if isinstance(line, dict) and isinstance(line.get("frames"), int):
                    out[s] = line
        return out

    def _shipped(self, step: int) -> bool:
        """Whether checkpoint ``step`` was written by ``ship_skill`` (parameters alone)."""
        try:
            return SHIPPED_FROM in self.checkpointer.restore_host(step)
        except Exception:  # noqa: BLE001 - an unreadable host: just a damaged checkpoint
            return False

    def _set_aside(self, step: int) -> pathlib.Path:
        folder = self.dir / "damaged"
        self.checkpointer.set_aside(step, folder)
        if self.sidecar is not None and self._sidecar_path(step).exists():
            self._sidecar_path(step).replace(folder / f"{self.sidecar}-{step}.npz")
        return folder

    def _sidecar_path(self, step: int) -> pathlib.Path:
        return self.dir / self.sidecar / f"{step}.npz"

    def commit(self, state, host: dict, metrics: dict, save_sidecar=None) -> None:
        """Save one log interval as a unit (see the module docstring); ``host["frames"]`` numbers it."""
        step = int(host["frames"])
        if save_sidecar is not None:
            path = self._sidecar_path(step)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{step}.tmp.npz")
            save_sidecar(tmp)
            tmp.replace(path)
        self.checkpointer.save(step, state, {**host, "metrics": finite(metrics)})
        self.writer.write(metrics)
        if save_sidecar is not None:
            kept = {f"{s}.npz" for s in self.checkpointer.all_steps()}
            for old in (self.dir / self.sidecar).glob("*.npz"):
                if old.name not in kept:
                    old.unlink(missing_ok=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.writer is not None:
            self.writer.close()
        self.checkpointer.close()

    def last_line(self) -> dict:
        return last_line(self.dir)

