"""benchmarks/figure4.py: its grid through a real local Ray head, resumption, bad input."""

import contextlib
import json
import os
import pathlib
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest
from support import CACHE, ROOT

SCRIPT = str(ROOT / "benchmarks" / "figure4.py")
# A subset of the --quick grid that keeps the test short: one flat baseline and one planner
# (the evaluation-only bot), on one level. The other methods go through the same code path.
SUBSET = ["--quick", "--methods", "flat-a2c", "bot", "--levels", "BabyAI-GoToObjMazeOpen-v0"]
ENV = {**os.environ, "JAX_PLATFORMS": "cpu", **CACHE}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_head():
    """A Ray head on 127.0.0.1 (``ray start --block`` in its own process group, killed afterwards)."""
    pytest.importorskip("ray")
    port = _free_port()
    temp_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit 107 chars
    # Ray 2.61 turns token authentication on by default: the head and the driver share a token file.
    token = pathlib.Path(temp_dir) / "auth_token"
    token.write_text(secrets.token_hex(32))
    ENV["RAY_AUTH_TOKEN_PATH"] = str(token)
    head = subprocess.Popen(
        [str(ROOT / ".venv" / "bin" / "ray"), "start", "--head", "--block", "--node-ip-address", "127.0.0.1",
         "--port", str(port), "--num-cpus", "2", "--include-dashboard=false", "--temp-dir", temp_dir,
         "--disable-usage-stats"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV, start_new_session=True)
    try:
        deadline = time.time() + 90
        while time.time() < deadline:  # the GCS listens on the port once the head is up
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert head.poll() is None, "ray start exited"
            time.sleep(0.5)
        yield f"127.0.0.1:{port}"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(5)  # SIGTERM makes ray start drain for ~30 s against a GCS already gone
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(head.pid, signal.SIGKILL)
            head.wait()
        ENV.pop("RAY_AUTH_TOKEN_PATH", None)
        shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.mark.slow
def test_quick_grid_through_a_local_ray_head_then_resumes_locally(ray_head, tmp_path):
    out = subprocess.run([sys.executable, SCRIPT, *SUBSET, "--run-root", str(tmp_path), "--ray", ray_head],
                         capture_output=True, text=True, env=ENV, timeout=400)
    assert out.returncode == 0, out.stderr[-3000:]
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    level = figures["BabyAI-GoToObjMazeOpen-v0"]
    assert set(level) == {"flat-a2c", "bot"}
    assert level["flat-a2c"]["frames"] >= 256 and 0 <= level["flat-a2c"]["success_rate_mean"] <= 1
    assert level["bot"]["trained"] is False and level["bot"]["return_mean_mean"] is not None
    run = tmp_path / "BabyAI-GoToObjMazeOpen-v0"
    assert (run / "flat-a2c-s1" / "metrics.jsonl").exists()  # gathered back from the task
    assert any((run / "flat-a2c-s1" / "checkpoints").iterdir())
    for name in ("results.json", "figure4.md", "BabyAI-GoToObjMazeOpen-v0.png"):
        assert (tmp_path / name).exists(), name

    # A second call (no Ray) finds every run finished and only rebuilds the outputs.
    before = (run / "flat-a2c-s1" / "metrics.jsonl").read_text()
    again = subprocess.run([sys.executable, SCRIPT, *SUBSET, "--run-root", str(tmp_path)],
                           capture_output=True, text=True, env=ENV, timeout=120)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "2 of 2 done before" in again.stderr
    assert (run / "flat-a2c-s1" / "metrics.jsonl").read_text() == before
    assert json.loads(again.stdout.strip().splitlines()[-1]) == figures


@pytest.mark.parametrize("args,needle", [
    (["--methods", "flat-sac"], "flat-sac"),
    (["--levels", "BabyAI-Nope-v0"], "unknown environment"),
    (["--frames", "0"], "frames"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, args, needle):
    out = subprocess.run([sys.executable, SCRIPT, *args, "--run-root", str(tmp_path / "x")],
                         capture_output=True, text=True, env=ENV, timeout=60)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1 and needle in out.stderr, out.stderr
    assert not (tmp_path / "x").exists()


def test_finished_and_run_folder_archives(tmp_path):
    """What resumption and Ray transport rest on: a run is finished only at its frame budget (or,
    evaluation-only, with its result.json); a folder survives pack/unpack and replaces the old one."""
    from jaxhrl.runs import grid as experiments

    run = tmp_path / "run"
    job = experiments.Job(run, "train/flat.py", (), frames=512)
    assert not experiments.finished(job)
    run.mkdir()
    (run / "metrics.jsonl").write_text('{"frames": 256}\n')
    assert not experiments.finished(job)  # killed half-way: runs again (and resumes)
    (run / "metrics.jsonl").write_text('{"frames": 256}\n{"frames": 640}\n')
    assert experiments.finished(job)
    assert not experiments.finished(experiments.Job(run, "train/planner.py", (), frames=None))
    (run / "checkpoints" / "4").mkdir(parents=True)
    (run / "checkpoints" / "4" / "state").write_bytes(b"\0\1\2")
    archive = experiments.pack(run)
    (run / "stale").write_text("replaced by the archive")
    experiments.unpack(archive, run)
    assert sorted(p.relative_to(run).as_posix() for p in run.rglob("*")) == [
        "checkpoints", "checkpoints/4", "checkpoints/4/state", "metrics.jsonl"]
    assert experiments.pack(tmp_path / "none") is None
