"""Grid runs as Ray tasks on an existing cluster. A run folder travels to its task as a tar
archive and comes back the same way, so the cluster needs no shared disk."""

from __future__ import annotations

import io
import os
import pathlib
import shutil
import socket
import sys
import tarfile
import tempfile
import threading

from jaxhrl.runs import grid
from jaxhrl.runs.provenance import ROOT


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


def _remote_run(job: grid.Job, archive: bytes | None) -> tuple[bytes, str | None]:
    """A Ray task: unpack the run folder, run the job in it, send the folder back with the error
    (None on success), so a failed run's stdout.log and checkpoints come back too."""
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = pathlib.Path(tmp) / "run"
        if archive is not None:
            unpack(archive, run_dir)
        # With the code shipped as the job's working_dir the task starts inside that copy, and
        # ``python -m`` imports jaxhrl from there.
        try:
            grid.execute(job, run_dir)
            error = None
        except RuntimeError as err:
            error = str(err)
        return pack(run_dir), error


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


def run_ray(jobs: list[grid.Job], address: str, ship_code: bool = True, on_done=None) -> None:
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
        refs = {task.remote(j, pack(j.run_dir)): j for j in jobs if not grid.finished(j)}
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
