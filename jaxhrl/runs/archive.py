"""Archiving a grid run: its small outputs copied to a folder that outlives the run folder, e.g.
one kept in the repository while runs/ is not. A finished archive counts as a finished run
(`jaxhrl.runs.grid.finished_dir`)."""

from __future__ import annotations

import os
import pathlib
import shutil

from jaxhrl.runs.cputime import CPU
from jaxhrl.runs.grid import RESULT
from jaxhrl.runs.provenance import PROVENANCE

# What is worth keeping of a run folder beyond it: a few kB of figures and the configuration, never
# checkpoints, replay, tensorboard or label caches. The file that makes a run finished comes last,
# so an archive interrupted between two copies is not taken for a finished run.
SMALL_OUTPUTS = ("config.json", CPU, PROVENANCE, "metrics.jsonl", RESULT)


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
