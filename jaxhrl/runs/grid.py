"""Grids of runs for benchmarks/: each run is one train/*.py subprocess with its own run folder,
run through a local pool or as Ray tasks on an existing cluster, skipped when already finished.

A run folder is the unit of resumption and of transport: a finished run (its metrics.jsonl has
reached the frame budget, or an evaluation-only run has its result.json) is never run again; an
unfinished one resumes from its checkpoints (the scripts' --resume). On Ray, the folder travels
to the task as a tar archive and comes back the same way, so the cluster needs no shared disk.

A run folder can also be archived: its small outputs (`SMALL_OUTPUTS`) copied to a folder that
outlives it, e.g. one kept in the repository while runs/ is not; a finished archive counts as a
finished run (`finished_dir`).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import datetime
import importlib.metadata
import io
import json
import os
import pathlib
import platform
import shutil
import socket
import subprocess
import sys
import tarfile
import tempfile
import threading
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
RESULT = "result.json"  # an evaluation-only run's figures (the script's last stdout line)
CPU = "cpu.json"  # the run's CPU and wall seconds, summed over its (resumed) invocations
# The running invocation's seconds so far, rewritten every CPU_POLL_S: what a killed invocation
# had spent by its last poll, added to cpu.json when the run is next started.
CPU_SO_FAR = "cpu.so-far.json"
CPU_POLL_S = 60.0
PROVENANCE = "provenance.jsonl"  # one line per invocation: the code, XLA flags and libraries it ran with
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


# What is worth keeping of a run folder beyond it: a few kB of figures and the configuration, never
# checkpoints, replay, tensorboard or label caches. The file that makes a run finished comes last,
# so an archive interrupted between two copies is not taken for a finished run.
SMALL_OUTPUTS = ("config.json", CPU, PROVENANCE, "metrics.jsonl", RESULT)
# The tracked paths a run's numbers depend on (the skills are tracked files): changes elsewhere
# (the docs a grid rewrites as it goes) do not make the tree count as modified.
CODE_PATHS = ("jaxhrl", "skills", "train", "benchmarks", "pyproject.toml")
LIBRARIES = ("jax", "jaxlib", "flax", "optax", "numpy", "minigrid", "gymnasium")


def copy_atomic(src, dest) -> None:
    """Copy ``src`` to ``dest`` through a temporary name beside it: a kill leaves the old file or
    the new one, never half of one."""
    dest = pathlib.Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.tmp")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dest)


def archive(run_dir, archive_dir) -> None:
    """Copy the `SMALL_OUTPUTS` that ``run_dir`` holds into ``archive_dir``."""
    run_dir, archive_dir = pathlib.Path(run_dir), pathlib.Path(archive_dir)
    for name in SMALL_OUTPUTS:
        if (run_dir / name).exists():
            copy_atomic(run_dir / name, archive_dir / name)


def execute(job: Job, run_dir=None) -> None:
    """Run ``job`` to completion in ``run_dir`` (default job.run_dir); output appends to stdout.log."""
    run_dir = pathlib.Path(run_dir or job.run_dir)
    if run_dir.exists():  # also a run whose last invocation was killed after writing its last line
        _count_killed_invocation(run_dir)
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
        status, usage = _wait_polling_cpu(child.pid, run_dir, start)
        child.returncode = os.waitstatus_to_exitcode(status)
        add_cpu_time(run_dir, usage.ru_utime + usage.ru_stime, time.perf_counter() - start)
        (run_dir / CPU_SO_FAR).unlink(missing_ok=True)
        stdout.seek(0)
        output = stdout.read()
        log.write(output)
    if child.returncode != 0:
        raise RuntimeError(f"{job.name}: {job.program} exited {child.returncode} "
                           f"(see {run_dir / 'stdout.log'})")
    if job.frames is None:
        lines = output.strip().splitlines()
        (run_dir / RESULT).write_text((lines[-1] if lines else "{}") + "\n")


def _wait_polling_cpu(pid: int, run_dir: pathlib.Path, start: float):
    """Wait for the child ``pid``; every `CPU_POLL_S` write its seconds so far to `CPU_SO_FAR`.
    Returns wait4's (status, rusage): the child's own CPU time, which the pool's other runs do
    not blur."""
    next_poll = time.perf_counter() + CPU_POLL_S
    while True:
        done, status, usage = os.wait4(pid, os.WNOHANG)
        if done:
            return status, usage
        if time.perf_counter() >= next_poll:
            cpu_s = process_cpu_seconds(pid)
            if cpu_s is not None:
                _write_json(run_dir / CPU_SO_FAR, {"cpu_s": cpu_s, "wall_s": time.perf_counter() - start})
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


def _count_killed_invocation(run_dir: pathlib.Path) -> None:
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
    _write_json(path, total)


def _write_json(path: pathlib.Path, figures: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    # to the millisecond: a run of a fraction of a second still shows its time
    rounded = {k: round(v, 3) if isinstance(v, float) else v for k, v in figures.items()}
    tmp.write_text(json.dumps(rounded) + "\n")
    os.replace(tmp, path)


def provenance(env: dict) -> dict:
    """What a run's numbers depend on besides its config.json: the git commit of the code and
    skills (None outside a git checkout, e.g. code shipped to a Ray cluster) and whether they
    differed from it, the XLA flags, the library versions and the CPU model (XLA compiles for the
    host's instruction set, so float results, and with them a run, may differ between machines)."""
    def git(*args):
        try:
            out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=60)
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    changes = git("status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS) if commit else None
    versions = {}
    for name in LIBRARIES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return {"started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "host": socket.gethostname(), "cpu": cpu_model(), "commit": commit,
            "modified": None if changes is None else bool(changes), "xla_flags": env.get("XLA_FLAGS"),
            "python": sys.version.split()[0], **versions}


def cpu_model() -> str:
    """The CPU's model name and its vector extensions (what XLA's code generation depends on)."""
    try:
        info = pathlib.Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor() or platform.machine()
    fields = dict(line.split(":", 1) for line in info if ":" in line)  # per CPU, all alike: the last wins
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    vector = sorted(f for f in fields.get("flags", "").split() if f.startswith(("avx", "fma", "amx")))
    return " ".join([fields.get("model name") or platform.machine(), *vector])


def add_provenance(run_dir, env: dict) -> None:
    """Append this invocation's `provenance` line to ``run_dir``'s provenance.jsonl."""
    with open(pathlib.Path(run_dir) / PROVENANCE, "a") as f:
        f.write(json.dumps(provenance(env)) + "\n")


def cpu_seconds(run_dir) -> float | None:
    """The CPU seconds a finished run recorded (None for runs made before it was recorded)."""
    path = pathlib.Path(run_dir) / CPU
    return json.loads(path.read_text())["cpu_s"] if path.exists() else None


def pack(run_dir) -> bytes | None:
    """``run_dir`` as tar.gz bytes (None when it does not exist)."""
    run_dir = pathlib.Path(run_dir)
    if not run_dir.exists():
        return None
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        tar.add(run_dir, arcname=".")
    return buf.getvalue()


def unpack(archive: bytes, run_dir) -> None:
    """Replace ``run_dir`` by the folder in ``archive`` (written beside it, then swapped in)."""
    run_dir = pathlib.Path(run_dir)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = pathlib.Path(tempfile.mkdtemp(dir=run_dir.parent, prefix=f".{run_dir.name}."))
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        tar.extractall(tmp, filter="data")
    if run_dir.exists():
        shutil.rmtree(run_dir)
    tmp.rename(run_dir)


def _remote_run(job: Job, archive: bytes | None) -> tuple[bytes, str | None]:
    """A Ray task: unpack the run folder, run the job in it, send the folder back with the error
    (None on success), so a failed run's stdout.log and checkpoints come back too."""
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = pathlib.Path(tmp) / "run"
        if archive is not None:
            unpack(archive, run_dir)
        # With the code shipped as the job's working_dir the task starts inside that copy, and
        # ``python -m`` imports jaxhrl from there.
        try:
            execute(job, run_dir)
            error = None
        except RuntimeError as err:
            error = str(err)
        return pack(run_dir), error


def run_local(jobs: list[Job], workers: int, on_done=None) -> None:
    """Run the unfinished jobs, ``workers`` subprocesses at a time; raises the first failure."""
    todo = [j for j in jobs if not finished(j)]
    with concurrent.futures.ThreadPoolExecutor(max(workers, 1)) as pool:
        futures = {pool.submit(execute, j): j for j in todo}
        for future in concurrent.futures.as_completed(futures):
            future.result()
            if on_done:
                on_done(futures[future])


class ClusterError(RuntimeError):
    """The Ray cluster cannot be reached or does not accept this driver: one line for the user."""


def connect_ray(address: str, ship_code: bool = True, timeout_s: float = 30.0) -> None:
    """``ray.init`` of the driver, failing within ``timeout_s`` with a ClusterError.

    A wrong address is found by a plain TCP connect first (seconds, not Ray's minute of retries);
    a cluster that answers but never accepts the driver (e.g. token authentication on one side
    only) makes ``ray.init`` wait forever, so it runs in a daemon thread that is given up on.
    ``ship_code``: upload this checkout (less runs/, logs/, .venv) as the tasks' working_dir, so
    cluster nodes need only the Python environment (``pip install -e .`` of the same versions).
    """
    import ray

    if address != "auto":
        host, sep, port = address.rpartition(":")
        if not sep or not host or not port.isdigit():
            raise ClusterError(f"--ray {address!r}: expected HOST:PORT or auto")
        try:
            socket.create_connection((host, int(port)), timeout=min(5.0, timeout_s)).close()
        except OSError as err:
            raise ClusterError(f"no Ray cluster at {address} ({err.strerror or type(err).__name__})") from None
    runtime_env = {"working_dir": str(ROOT), "excludes": [
        "runs/", "logs/", ".venv/", ".git/", ".pytest_cache/", "*.egg-info/", "__pycache__/"]} if ship_code else {}
    outcome = {}

    def init():
        try:
            ray.init(address=address, runtime_env=runtime_env, log_to_driver=False,
                     logging_level="WARNING", configure_logging=True)
        except BaseException as err:  # noqa: BLE001 - reported by the caller's thread
            outcome["error"] = err

    thread = threading.Thread(target=init, name="ray-init", daemon=True)
    # Ray's core logs its retries straight to file descriptor 2; the outcome is reported below.
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
        thread.start()
        thread.join(timeout_s)
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    if thread.is_alive():
        raise ClusterError(f"the Ray cluster at {address} did not accept this driver within {timeout_s:g} s "
                           "(token authentication on one side only? see RAY_AUTH_MODE)")
    if "error" in outcome:
        err = outcome["error"]
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise ClusterError(f"cannot connect to the Ray cluster at {address}: {type(err).__name__}"
                           f"{': ' + first[:300] if first else ''}")


def run_ray(jobs: list[Job], address: str, ship_code: bool = True, on_done=None) -> None:
    """Submit each unfinished job as a Ray task (1 CPU) to the cluster at ``address`` (connecting
    with `connect_ray` unless already connected).

    A task's run folder is gathered into job.run_dir when it finishes; an interrupted task's
    progress stays on its worker (the next submission resumes from the last gathered state).
    """
    import ray

    if not ray.is_initialized():
        connect_ray(address, ship_code)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(_remote_run)
        refs = {task.remote(j, pack(j.run_dir)): j for j in jobs if not finished(j)}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            job = refs.pop(done[0])
            archive, error = ray.get(done[0])
            unpack(archive, job.run_dir)
            if error:
                raise RuntimeError(f"{job.name}: failed on the cluster (see {job.run_dir / 'stdout.log'})")
            if on_done:
                on_done(job)
    finally:
        ray.shutdown()
