"""Host-side metrics: one JSON line per log interval in metrics.jsonl, and TensorBoard scalars."""

from __future__ import annotations

import json
import math
import pathlib
import sys
import time

from tensorboardX import SummaryWriter


def read_lines(path) -> list[dict]:
    """The metrics lines of ``path``; a damaged line (e.g. cut by a kill) is skipped with a warning."""
    path = pathlib.Path(path)
    out = []
    for number, text in enumerate(path.read_text(errors="replace").splitlines(), 1):
        if not text.strip():
            continue
        try:
            line = json.loads(text)
            if not isinstance(line, dict) or not isinstance(line.get("frames"), int):
                raise ValueError("no frames")
        except ValueError:
            print(f"warning: {path}:{number} is not a metrics line; dropped", file=sys.stderr)
            continue
        out.append(line)
    return out


def finite(metrics: dict) -> dict:
    return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in metrics.items()}


class MetricsWriter:
    def __init__(self, run_dir, resume_frames: int | None = None, resume_line: dict | None = None,
                 saved_lines: dict[int, dict] | None = None):
        """With ``resume_frames`` (the step resumed from), lines logged after it are dropped, so no
        interval appears twice; ``resume_line`` (that step's own line, saved with its checkpoint)
        replaces whatever the file holds for it, so a kill between checkpoint and log loses nothing.
        ``saved_lines`` (frames -> line, of the older checkpoints kept) fill in the lines before
        it that the file lacks (a damaged line, a deleted file), with a warning naming them."""
        run_dir = pathlib.Path(run_dir)
        self.path = run_dir / "metrics.jsonl"
        if resume_frames is not None and (self.path.exists() or saved_lines or resume_line is not None):
            logged = read_lines(self.path) if self.path.exists() else []
            if resume_line is None:
                kept = {ln["frames"]: ln for ln in logged if ln["frames"] <= resume_frames}
            else:
                kept = {ln["frames"]: ln for ln in logged if ln["frames"] < resume_frames}
            restored = sorted(f for f in (saved_lines or {}) if f < resume_frames and f not in kept)
            for frames in restored:
                kept[frames] = saved_lines[frames]
            if resume_line is not None:
                kept[resume_frames] = resume_line
            if restored:
                print(f"warning: {self.path} lacked the lines of frames {', '.join(map(str, restored))}; "
                      "restored from their checkpoints", file=sys.stderr)
            tmp = self.path.with_suffix(".jsonl.tmp")
            tmp.write_text("".join(json.dumps(kept[f]) + "\n" for f in sorted(kept)))
            tmp.replace(self.path)
        self._file = self.path.open("a")
        # purge_step: TensorBoard hides events of earlier files from this step on (no repeated
        # steps). The resumed step's own scalars are purged too and logged again from its line:
        # a kill between checkpoint and log may have left them unwritten.
        purge = None if resume_frames is None else resume_frames + (resume_line is None)
        # Event files are named by the second they were opened in; the suffix (nanoseconds of that
        # second) keeps a writer opened within the same second from overwriting the last one,
        # and keeps their names in the order TensorBoard reads them.
        self._tb = SummaryWriter(str(run_dir / "tensorboard"), purge_step=purge,
                                 filename_suffix=f".{time.time_ns() % 10**9:09d}")
        if resume_line is not None:
            self._scalars(finite(resume_line))

    def write(self, metrics: dict) -> None:
        metrics = finite(metrics)
        self._file.write(json.dumps(metrics) + "\n")
        self._file.flush()
        self._scalars(metrics)

    def _scalars(self, metrics: dict) -> None:
        for name, value in metrics.items():
            if name != "frames" and isinstance(value, (int, float)) and not isinstance(value, bool):
                self._tb.add_scalar(name, value, metrics["frames"])
        self._tb.flush()

    def close(self) -> None:
        self._file.close()
        self._tb.close()


def last_line(run_dir) -> dict:
    """The last metrics line of a run (a resumed run that was already finished reports it)."""
    path = pathlib.Path(run_dir) / "metrics.jsonl"
    lines = read_lines(path) if path.exists() else []
    return lines[-1] if lines else {}
