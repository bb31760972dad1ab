"""What a grid run's numbers depend on besides its config.json: one line per invocation in the
run folder's provenance.jsonl (the code's commit, XLA flags, library versions and CPU)."""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import pathlib
import platform
import socket
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
PROVENANCE = "provenance.jsonl"
# The tracked paths a run's numbers depend on (the skills are tracked files): changes elsewhere
# (the docs a grid rewrites as it goes) do not make the tree count as modified.
CODE_PATHS = ("jaxhrl", "skills", "train", "benchmarks", "pyproject.toml")
LIBRARIES = ("jax", "jaxlib", "flax", "optax", "numpy", "minigrid", "gymnasium")


def provenance(env: dict) -> dict:
    """The git commit of the code and skills (None outside a git checkout, e.g. code shipped to a
    Ray cluster) and whether they differed from it, the XLA flags, the library versions and the
    CPU model (XLA compiles for the host's instruction set, so float results, and with them a run,
    may differ between machines)."""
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
