"""Command-line plumbing shared by the programs and benchmarks: tyro parsing with one-line errors,
run-folder checks, and the one way a trainer resumes."""

from __future__ import annotations

import contextlib
import io
import json
import math
import pathlib
import re
import shutil
import sys
import tempfile

import tyro

from jaxhrl.runs import config as run_config
from jaxhrl.runs import ranges


class UsageError(Exception):
    """Bad user input: reported as one line on stderr with exit code 2."""


def fail(message: str):
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def strict(value):
    """``value`` with every NaN or infinite float (nested in dicts and lists too) made None:
    what JSON can hold (`json.dumps` would write NaN, which other readers reject)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict(v) for v in value]
    return value


def print_line(line: dict) -> dict:
    """Print a program's last line, strict JSON; returns what was printed."""
    line = strict(line)
    print(json.dumps(line, allow_nan=False))
    return line


def parse(cls, args=None, description=None):
    """``tyro.cli(cls)``, but a parse error, or a number outside its range (`config.check_ranges`),
    becomes one line on stderr and exit code 2."""
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            cfg = tyro.cli(cls, args=args, description=description)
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
    try:
        ranges.check_ranges(cfg)
    except run_config.ConfigError as err:
        fail(str(err))
    return cfg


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


# What a trainer writes into its run folder before its first checkpoint (a label cache is kept:
# its labels were paid for, and it does not make the folder hold a run).
RUN_FILES = ("config.json", "config.json.tmp", "metrics.jsonl", "metrics.jsonl.tmp", "tensorboard",
             "checkpoints", "replay")


def run_trainer(train, cfg) -> dict:
    """``train(cfg)``, for a program: a run folder that cannot be resumed (no readable checkpoint,
    damaged config.json) is one line on stderr and exit 2; and a run that fails before its first
    checkpoint (e.g. a model that cannot be loaded) takes what it wrote with it, so the next run of
    the command is not told the folder already holds a run. Other errors are raised after that."""
    from jaxhrl.runs.checkpoint import CheckpointError
    from jaxhrl.runs.scaffold import RunError

    run_dir = pathlib.Path(cfg.run_dir)
    try:
        return train(cfg)
    except BaseException as err:
        if not has_checkpoint(run_dir):
            for name in RUN_FILES:
                path = run_dir / name
                if path.is_dir():
                    shutil.rmtree(path, ignore_errors=True)
                elif path.exists():
                    path.unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                run_dir.rmdir()  # only when empty
        if isinstance(err, (RunError, CheckpointError, run_config.ConfigError)):
            fail(str(err))
        raise


def has_checkpoint(run_dir) -> bool:
    checkpoints = pathlib.Path(run_dir) / "checkpoints"
    return checkpoints.is_dir() and any(checkpoints.iterdir())


def resume_or_new(cfg):
    """The config a trainer runs with: the saved one with ``--resume`` (`config.resumed`), else
    ``cfg``, refusing a run folder that already holds a run."""
    run_dir = pathlib.Path(cfg.run_dir)
    saved = run_dir / "config.json"
    if cfg.resume and saved.exists():
        try:
            cfg, notes = run_config.resumed(cfg, run_dir)
        except run_config.ConfigError as err:
            raise UsageError(str(err)) from None
        for note in notes:
            print(f"note: {note}", file=sys.stderr)
        return cfg
    if not cfg.resume and (saved.exists() or (run_dir / "metrics.jsonl").exists()) and _holds_a_run(run_dir):
        raise UsageError(f"run dir {str(run_dir)!r} already holds a run: pass --resume or pick another")
    return cfg


def _holds_a_run(run_dir: pathlib.Path) -> bool:
    """A checkpoint or a metrics line: a run killed before its first checkpoint left only its
    config (and an empty log), which a new run may replace."""
    metrics = run_dir / "metrics.jsonl"
    return has_checkpoint(run_dir) or (metrics.exists() and metrics.stat().st_size > 0)


def check_ranges(cfg) -> None:
    """`config.check_ranges` as a UsageError: every number of ``cfg`` in its range."""
    try:
        ranges.check_ranges(cfg)
    except run_config.ConfigError as err:
        raise UsageError(str(err)) from None


def load_run(load, *args):
    """``load(*args)`` (a run's config and newest readable checkpoint, for evaluation): a folder
    with no checkpoint, a damaged config.json or no readable checkpoint is one line, exit 2."""
    from jaxhrl.runs.checkpoint import CheckpointError

    try:
        return load(*args)
    except (FileNotFoundError, run_config.ConfigError, CheckpointError) as err:
        fail(str(err))


def run_kind(run_dir) -> str | None:
    """What ran in ``run_dir``, by the keys of its config.json: "planner", "skill" or "flat"
    (None: unreadable, or none of these)."""
    try:
        data = run_config.load_json(run_dir)
    except run_config.ConfigError:
        return None
    if "dqn" in data:
        return "planner"
    if "skill" in data:
        return "skill"
    return "flat" if "algo" in data else None


_EVALUATES = {"planner": "train/eval_planner.py", "skill": "train/eval_skill.py", "flat": "train/eval_skill.py"}


def check_eval_args(run_dir, episodes: int, env: str | None, kind: str) -> None:
    """The checks every evaluation command makes before loading anything (fails with exit 2):
    ``kind`` "planner" takes planner runs, "skill" skill and flat runs (one policy each)."""
    from jaxhrl.env import envs

    if episodes <= 0:
        fail(f"--episodes must be positive, got {episodes}")
    if not (pathlib.Path(run_dir) / "config.json").exists():
        fail(f"{str(run_dir)!r} is not a {kind} run dir (no config.json)")
    found = run_kind(run_dir)
    if found is not None and (found == "planner") != (kind == "planner"):
        fail(f"{str(run_dir)!r} is a {found} run, not a {kind} run ({_EVALUATES[found]} evaluates it)")
    if env is not None:
        try:
            envs.check_env_id(env)
        except ValueError as err:
            fail(str(err))


def check_output(path, option: str) -> None:
    """Fail (exit 2) unless ``path`` can be written: the closest folder that exists on its way
    is a folder files can be created in, and ``path`` is not a folder. Checked before the work
    whose result it receives."""
    path = pathlib.Path(path).absolute()
    if path.is_dir():
        fail(f"{option} {path}: is a folder")
    parent = next(p for p in path.parents if p.exists())
    if not parent.is_dir():
        fail(f"{option} {path}: {parent} is not a folder")
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as err:
        fail(f"{option} {path}: cannot write in {parent} ({err.strerror or err})")
