"""benchmarks/figure4.py --ray with a cluster it cannot use: one line, exit 2, within seconds,
nothing written (only 127.0.0.1 is ever contacted)."""

import os
import socket
import subprocess
import sys
import time

import pytest
from support import CACHE, ROOT

SCRIPT = str(ROOT / "benchmarks" / "figure4.py")
SUBSET = ["--quick", "--methods", "bot", "--levels", "BabyAI-GoToObj-v0"]


def figure4(tmp_path, address, *extra, env=()):
    env = {**os.environ, "JAX_PLATFORMS": "cpu", **CACHE, **dict(env)}
    t = time.monotonic()
    out = subprocess.run([sys.executable, SCRIPT, *SUBSET, "--run-root", str(tmp_path / "root"), "--ray", address,
                          *extra], capture_output=True, text=True, env=env, timeout=120)
    return out, time.monotonic() - t


@pytest.fixture(scope="module")
def malformed(tmp_path_factory):
    """The script on an address it never contacts: its output, and its seconds, which are its
    start-up (imports) on this machine at this load, the yardstick of "at once" below."""
    pytest.importorskip("ray")
    root = tmp_path_factory.mktemp("malformed")
    out, seconds = figure4(root, "no-port-here")
    return out, seconds, root


def test_an_address_where_nothing_listens_fails_at_once(tmp_path, malformed):
    startup_seconds = malformed[1]
    with socket.socket() as s:  # a free port, closed again: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out, seconds = figure4(tmp_path, f"127.0.0.1:{port}")
    assert out.returncode == 2 and out.stderr.strip().splitlines() == [
        f"error: no Ray cluster at 127.0.0.1:{port} (Connection refused)"], out.stderr[-2000:]
    assert seconds < startup_seconds + 20 and not (tmp_path / "root").exists()


def test_a_malformed_address_is_one_line(malformed):
    out, _, root = malformed
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1 and "HOST:PORT" in out.stderr
    assert not (root / "root").exists()


@pytest.mark.parametrize("auth", ["token", "disabled"])
def test_a_server_that_never_answers_gives_up_after_the_timeout(tmp_path, auth, malformed):
    """With token authentication on (no token here) Ray refuses at once; with it disabled, as with
    a cluster whose authentication differs, ray.init would wait forever."""
    startup_seconds = malformed[1]
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(16)  # accepts connections (the kernel does), never answers
        address = f"127.0.0.1:{server.getsockname()[1]}"
        env = {"RAY_AUTH_MODE": "disabled"} if auth == "disabled" else {}
        out, seconds = figure4(tmp_path, address, "--ray-timeout", "3", env=env)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and address in lines[0], out.stderr[-2000:]
    assert seconds < startup_seconds + 3 + 20 and not (tmp_path / "root").exists()
