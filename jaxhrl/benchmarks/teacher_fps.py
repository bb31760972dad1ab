"""What a teacher costs the planner's training loop: frames/s with no teacher, with the LLM served
by a separate llama.cpp server process (OpenAI-compatible, on 127.0.0.1), with the embedded
model in process, and with the embedded model in bounded-lag mode (every decision queried, a
label older than --lag-frames waited for), measured in one run on the same level, seed and frames.

Example: python benchmarks/teacher_fps.py --frames 40000
On a 2-core machine the server shares the cores with training: it is another process, not
another host. The last line is one JSON object of all figures.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import subprocess
import sys
import tempfile

from jaxhrl.runs import cli  # noqa: E402
from jaxhrl.runs.metrics import last_line


@dataclasses.dataclass(frozen=True)
class TeacherFpsConfig:
    env: str = "BabyAI-GoToImpUnlock-v0"
    frames: int = 40_000
    """Training frames per mode (one log line at the end: its fps excludes the evaluation)."""
    seed: int = 1
    modes: tuple[str, ...] = ("none", "server", "embedded")
    """none: no teacher; server: llama.cpp server process + openai client; embedded: in process;
    bounded: embedded, --query-interval 1 and --label-lag-frames LAG_FRAMES."""
    lag_frames: int = 64
    """bounded: frames of an env a queried label may lag before training waits for it."""


def _train(cfg: TeacherFpsConfig, run_dir: pathlib.Path, teacher_args: list[str]) -> dict:
    args = [sys.executable, "-m", "jaxhrl.programs.planner", "--env", cfg.env, "--seed", str(cfg.seed),
            "--frames", str(cfg.frames), "--log-interval", str(cfg.frames), "--eval-episodes", "2",
            "--run-dir", str(run_dir), "--no-progress", *teacher_args]
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ))
    return last_line(run_dir)


def main(args=None) -> dict:
    cfg = cli.parse(TeacherFpsConfig, args, description=__doc__)
    if cfg.frames <= 0 or cfg.lag_frames < 0 or not set(cfg.modes) <= {"none", "server", "embedded", "bounded"}:
        cli.fail("--frames must be positive, --lag-frames >= 0 and --modes among none, server, embedded, bounded")
    from jaxhrl.teachers.server import MODEL_ALIAS, local_llama_server

    out = {"env": cfg.env, "frames": cfg.frames, "load_before": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        for mode in cfg.modes:
            run_dir = pathlib.Path(tmp) / mode
            if mode == "none":
                line = _train(cfg, run_dir, ["--teacher", "none"])
            elif mode == "embedded":
                line = _train(cfg, run_dir, ["--teacher", "llm"])
            elif mode == "bounded":
                line = _train(cfg, run_dir, ["--teacher", "llm", "--query-interval", "1",
                                             "--label-lag-frames", str(cfg.lag_frames)])
            else:
                with local_llama_server() as url:
                    line = _train(cfg, run_dir, ["--teacher", "llm", "--llm.backend", "openai", "--llm.base-url", url,
                                                 "--llm.model", MODEL_ALIAS, "--llm.structured", "json_object_schema"])
            out[mode] = {k.split("/")[-1]: line.get(k) for k in (
                "fps", "teacher/labels", "teacher/labels_per_s", "teacher/queued", "teacher/errors",
                "teacher/latency_p50", "teacher/blocked_s", "teacher/label_fraction",
                "teacher/decision_label_fraction", "teacher/decisions", "teacher/hits", "teacher/waits",
                "teacher/wait_s", "teacher/stored")}
            print(f"{mode:9s} fps {line['fps']:8.1f}  labels {line.get('teacher/labels')}  "
                  f"blocked {line.get('teacher/blocked_s')}", flush=True)
    for mode in ("server", "embedded", "bounded"):
        if mode in out and "none" in out:
            out[f"{mode}_fps_ratio"] = out[mode]["fps"] / out["none"]["fps"]
    out["load_after"] = os.getloadavg()[0]
    cli.print_line(out)
    return out


if __name__ == "__main__":
    main()
