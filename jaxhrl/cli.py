"""Command-line plumbing shared by train/ and benchmarks/: tyro parsing with one-line errors."""

from __future__ import annotations

import contextlib
import io
import pathlib
import re
import sys
import tempfile

import tyro


class UsageError(Exception):
    """Bad user input: reported as one line on stderr with exit code 2."""


def fail(message: str):
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def parse(cls, args=None, description=None):
    """``tyro.cli(cls)``, but a parse error becomes one line on stderr and exit code 2."""
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.cli(cls, args=args, description=description)
    except SystemExit as exit_:
        if exit_.code in (0, None):
            raise
        text = re.sub(r"\x1b\[[0-9;]*m", "", captured.getvalue())
        lines = [ln.strip(" │╭╮╰╯─┃━┏┓┗┛|") for ln in text.splitlines()]
        message = []
        for line in filter(None, lines):
            if line.lower().startswith(("argument helptext", "for full helptext")):
                break
            message.append(line)
        if not message:
            fail("invalid arguments (see --help)")
        fail(f"{message[0]}: {' '.join(message[1:])}".rstrip(": "))


def ensure_writable_dir(path) -> list[pathlib.Path]:
    """Create ``path`` if needed and check that files can be written there.

    Returns the folders it created (so a caller that fails later can remove them); raises
    UsageError without leaving anything behind if the folder cannot be made or written.
    """
    path = pathlib.Path(path)
    created = [p for p in [path, *path.parents] if not p.exists()][::-1]
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as err:
        for p in reversed(created):
            with contextlib.suppress(OSError):
                p.rmdir()
        raise UsageError(f"run dir {str(path)!r} is not writable: {err.strerror or err}") from None
    return created


def check_eval_args(run_dir, episodes: int, env: str | None, kind: str) -> None:
    """The checks every evaluation command makes before loading anything (fails with exit 2)."""
    from jaxhrl import envs

    if episodes <= 0:
        fail(f"--episodes must be positive, got {episodes}")
    if not (pathlib.Path(run_dir) / "config.json").exists():
        fail(f"{str(run_dir)!r} is not a {kind} run dir (no config.json)")
    if env is not None:
        try:
            envs.check_env_id(env)
        except ValueError as err:
            fail(str(err))
