"""Running the Figure 4 grid: every run not finished in its run folder nor in the archive, each
archived as it ends, locally or on a Ray cluster."""

from __future__ import annotations

import pathlib

from jaxhrl.benchmarks.figure4.methods import Figure4Config, jobs
from jaxhrl.runs import archive as archiving
from jaxhrl.runs import cluster
from jaxhrl.runs import grid as experiments


def archive_dir(cfg: Figure4Config, run: experiments.Job) -> pathlib.Path | None:
    """Where ``run``'s small outputs are archived (None without an archive)."""
    return cfg.archive_root / run.run_dir.relative_to(cfg.run_root) if cfg.archive_root else None


def finished_dir(cfg: Figure4Config, run: experiments.Job) -> pathlib.Path | None:
    """The folder to read ``run``'s finished outputs from: its run folder, else its archive."""
    return experiments.finished_dir(run, archive_dir(cfg, run))


def archive_run(cfg: Figure4Config, run: experiments.Job) -> None:
    if cfg.archive_root:
        archiving.archive(run.run_dir, archive_dir(cfg, run))


def archive_finished(cfg: Figure4Config, grid: list[experiments.Job]) -> None:
    """Archive every run finished in its run folder: runs that ended before the archive existed, or
    while a failure or a kill kept them from being archived as they ended."""
    for run in grid:
        if experiments.finished(run):
            archive_run(cfg, run)


def run_grid(cfg: Figure4Config, grid: list[experiments.Job]) -> None:
    """Run every job finished neither in its run folder nor in the archive, archiving each as it ends."""
    import tqdm

    archive_finished(cfg, grid)
    todo = [run for run in grid if finished_dir(cfg, run) is None]
    bar = tqdm.tqdm(total=len(todo), desc=f"runs ({len(grid) - len(todo)} of {len(grid)} done before)")

    def done(run: experiments.Job) -> None:
        archive_run(cfg, run)  # at once: a kill of the grid later on keeps this run
        bar.update(1)

    try:
        if cfg.ray:
            cluster.run_ray(todo, cfg.ray, cfg.ray_ship_code, on_done=done)
        else:
            experiments.run_local(todo, cfg.jobs, on_done=done)
    finally:
        bar.close()
        # A failed run ends the grid: keep what the others finished by then (the local pool
        # finishes them all before the failure is raised).
        archive_finished(cfg, grid)


def unfinished(cfg: Figure4Config) -> list[str]:
    """<level>/<method>-s<seed> of every run finished neither in its folder nor in the archive."""
    return [run.run_dir.relative_to(cfg.run_root).as_posix() for run in jobs(cfg)
            if finished_dir(cfg, run) is None]
