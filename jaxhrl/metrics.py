"""Host-side metrics: one JSON line per log interval in metrics.jsonl, and TensorBoard scalars."""

from __future__ import annotations

import json
import pathlib

from tensorboardX import SummaryWriter


class MetricsWriter:
    def __init__(self, run_dir, resume_frames: int | None = None):
        run_dir = pathlib.Path(run_dir)
        self.path = run_dir / "metrics.jsonl"
        if resume_frames is not None and self.path.exists():
            # Drop lines logged after the checkpoint we resume from, so no interval appears twice.
            lines = [ln for ln in self.path.read_text().splitlines()
                     if ln.strip() and json.loads(ln)["frames"] <= resume_frames]
            self.path.write_text("".join(ln + "\n" for ln in lines))
        self._file = self.path.open("a")
        self._tb = SummaryWriter(str(run_dir / "tensorboard"))

    def write(self, metrics: dict) -> None:
        self._file.write(json.dumps(metrics) + "\n")
        self._file.flush()
        for name, value in metrics.items():
            if name != "frames" and isinstance(value, (int, float)):
                self._tb.add_scalar(name, value, metrics["frames"])
        self._tb.flush()

    def close(self) -> None:
        self._file.close()
        self._tb.close()


def last_line(run_dir) -> dict:
    """The last metrics line of a run (a resumed run that was already finished reports it)."""
    path = pathlib.Path(run_dir) / "metrics.jsonl"
    lines = path.read_text().splitlines() if path.exists() else []
    return json.loads(lines[-1]) if lines else {}
