"""Grids of runs for benchmarks/: each run is one train/*.py subprocess with its own run folder,
run through a local pool (`run_local`) or as Ray tasks on an existing cluster
(`jaxhrl.runs.cluster`), skipped when already finished.

A run folder is the unit of resumption: a finished run (its metrics.jsonl has reached the frame
budget, or an evaluation-only run has its result.json) is never run again; an unfinished one
resumes from its checkpoints (the scripts' --resume). Each invocation records its CPU time
(`jaxhrl.runs.cputime`) and provenance (`jaxhrl.runs.provenance`); a finished run's small
outputs can be archived beyond its folder (`jaxhrl.runs.archive`).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

from jaxhrl.runs import cputime
from jaxhrl.runs.provenance import add_provenance

RESULT = "result.json"  # an evaluation-only run's figures (the script's last stdout line)
# One XLA thread per run when several share the machine (the runs, not XLA, fill the cores).
SINGLE_THREAD = {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}


@dataclasses.dataclass(frozen=True)
class Job:
    """One run: ``python -m <program> <args> --run-dir <run_dir>``."""

    run_dir: pathlib.Path
    program: str  # a module of jaxhrl.programs, e.g. "jaxhrl.programs.planner"
    args: tuple[str, ...]
    frames: int | None  # the frame budget; None: an evaluation-only run (prints one JSON line)
    env: tuple[tuple[str, str], ...] = ()  # extra environment variables

    @property
    def name(self) -> str:
        return str(self.run_dir)


def last_metrics(run_dir) -> dict:
    """The last line of ``run_dir/metrics.jsonl`` ({} when there is none)."""
    path = pathlib.Path(run_dir) / "metrics.jsonl"
    lines = path.read_text().splitlines() if path.exists() else []
    return json.loads(lines[-1]) if lines else {}


def metrics(run_dir) -> list[dict]:
    path = pathlib.Path(run_dir) / "metrics.jsonl"
    return [json.loads(ln) for ln in path.read_text().splitlines()] if path.exists() else []


def finished(job: Job, run_dir=None) -> bool:
    run_dir = pathlib.Path(run_dir or job.run_dir)
    if job.frames is None:
        return (run_dir / RESULT).exists()
    return last_metrics(run_dir).get("frames", 0) >= job.frames


def finished_dir(job: Job, archive_dir=None) -> pathlib.Path | None:
    """Where ``job``'s finished outputs are: its run folder, else ``archive_dir``; None when neither."""
    for run_dir in (job.run_dir, archive_dir):
        if run_dir is not None and finished(job, run_dir):
            return pathlib.Path(run_dir)
    return None


def execute(job: Job, run_dir=None) -> None:
    """Run ``job`` to completion in ``run_dir`` (default job.run_dir); output appends to stdout.log."""
    run_dir = pathlib.Path(run_dir or job.run_dir)
    if run_dir.exists():  # also a run whose last invocation was killed after writing its last line
        cputime.count_killed_invocation(run_dir)
    if finished(job, run_dir):
        return
    run_dir.mkdir(parents=True, exist_ok=True)
    args = [sys.executable, "-m", job.program, *job.args, "--run-dir", str(run_dir)]
    env = {**os.environ, **dict(job.env)}
    with open(run_dir / "stdout.log", "a") as log, tempfile.TemporaryFile("w+") as stdout:
        log.write(f"$ python {' '.join(args[1:])}\n")
        log.flush()
        add_provenance(run_dir, env)
        start = time.perf_counter()
        child = subprocess.Popen(args, stdout=stdout, stderr=log, env=env, text=True)
        status, usage = cputime.wait_polling_cpu(child.pid, run_dir, start)
        child.returncode = os.waitstatus_to_exitcode(status)
        cputime.add_cpu_time(run_dir, usage.ru_utime + usage.ru_stime, time.perf_counter() - start)
        (run_dir / cputime.CPU_SO_FAR).unlink(missing_ok=True)
        stdout.seek(0)
        output = stdout.read()
        log.write(output)
    if child.returncode != 0:
        raise RuntimeError(f"{job.name}: {job.program} exited {child.returncode} "
                           f"(see {run_dir / 'stdout.log'})")
    if job.frames is None:
        lines = output.strip().splitlines()
        (run_dir / RESULT).write_text((lines[-1] if lines else "{}") + "\n")


def run_local(jobs: list[Job], workers: int, on_done=None) -> None:
    """Run the unfinished jobs, ``workers`` subprocesses at a time; raises the first failure."""
    todo = [j for j in jobs if not finished(j)]
    with concurrent.futures.ThreadPoolExecutor(max(workers, 1)) as pool:
        futures = {pool.submit(execute, j): j for j in todo}
        for future in concurrent.futures.as_completed(futures):
            future.result()
            if on_done:
                on_done(futures[future])
