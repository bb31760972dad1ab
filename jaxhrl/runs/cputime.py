"""The CPU time of a grid's runs: each run folder's cpu.json sums the user + system seconds of
its invocations (a resumed run is several), as wait4 counts them for the child process, so the
pool's other runs do not blur them.

A running invocation rewrites its seconds so far every `CPU_POLL_S` to `CPU_SO_FAR`; what a
killed invocation had spent by its last poll is added to cpu.json when the run is next started.
"""

from __future__ import annotations

import json
import os
import pathlib
import time

CPU = "cpu.json"  # the run's CPU and wall seconds, summed over its (resumed) invocations
CPU_SO_FAR = "cpu.so-far.json"
CPU_POLL_S = 60.0


def wait_polling_cpu(pid: int, run_dir: pathlib.Path, start: float):
    """Wait for the child ``pid``; every `CPU_POLL_S` write its seconds so far to `CPU_SO_FAR`.
    Returns wait4's (status, rusage): the child's own CPU time."""
    next_poll = time.perf_counter() + CPU_POLL_S
    while True:
        done, status, usage = os.wait4(pid, os.WNOHANG)
        if done:
            return status, usage
        if time.perf_counter() >= next_poll:
            cpu_s = process_cpu_seconds(pid)
            if cpu_s is not None:
                write_json(run_dir / CPU_SO_FAR, {"cpu_s": cpu_s, "wall_s": time.perf_counter() - start})
            next_poll += CPU_POLL_S
        time.sleep(0.5)


def process_cpu_seconds(pid: int) -> float | None:
    """User + system seconds of a running process, all its threads and the children it has
    waited for, as wait4 counts them (Linux /proc; None elsewhere). Children still running are
    not counted: the grid's programs run their teachers in process."""
    try:
        stat = pathlib.Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()  # after the command name, which may hold spaces
    return sum(int(f) for f in fields[11:15]) / os.sysconf("SC_CLK_TCK")  # utime, stime, cutime, cstime


def count_killed_invocation(run_dir: pathlib.Path) -> None:
    """An invocation killed with its pool left its seconds so far: count them, once (the file is
    moved aside first: a kill in between loses them rather than counting them twice)."""
    so_far, counting = run_dir / CPU_SO_FAR, run_dir / f".{CPU_SO_FAR}.counting"
    if so_far.exists():
        os.replace(so_far, counting)
        spent = json.loads(counting.read_text())
        add_cpu_time(run_dir, spent["cpu_s"], spent["wall_s"], killed=True)
        counting.unlink()


def add_cpu_time(run_dir, cpu_s: float, wall_s: float, killed: bool = False) -> None:
    """Add one invocation's seconds to ``run_dir``'s cpu.json (a resumed run sums its parts). A
    ``killed`` invocation's are those of its last poll, up to `CPU_POLL_S` short; ``killed``
    counts them. Invocations killed before polls existed are missing: a lower bound for those."""
    path = pathlib.Path(run_dir) / CPU
    total = json.loads(path.read_text()) if path.exists() else {"cpu_s": 0.0, "wall_s": 0.0, "invocations": 0}
    total = {"cpu_s": total["cpu_s"] + cpu_s, "wall_s": total["wall_s"] + wall_s,
             "invocations": total["invocations"] + 1, "killed": total.get("killed", 0) + killed}
    write_json(path, total)


def write_json(path: pathlib.Path, figures: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    # to the millisecond: a run of a fraction of a second still shows its time
    rounded = {k: round(v, 3) if isinstance(v, float) else v for k, v in figures.items()}
    tmp.write_text(json.dumps(rounded) + "\n")
    os.replace(tmp, path)


def cpu_seconds(run_dir) -> float | None:
    """The CPU seconds a finished run recorded (None for runs made before it was recorded)."""
    path = pathlib.Path(run_dir) / CPU
    return json.loads(path.read_text())["cpu_s"] if path.exists() else None
