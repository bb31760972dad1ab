"""Copy a skill run into a folder fit to ship: its config.json and metrics.jsonl and its newest
readable checkpoint with the parameters alone (no optimiser state: a third of the size).

Example: python train/ship_skill.py --run-dir runs/win10/goto --dest skills/mine/goto
The shipped folder loads like its run (`load_skills`, `train/eval_skill.py`, `--warm-start.run`);
`--resume` cannot continue it (no optimiser state): start a new run from it with --warm-start.run.
"""

from __future__ import annotations

import dataclasses
import pathlib
import shutil

from jaxhrl.runs import cli


@dataclasses.dataclass(frozen=True)
class ShipConfig:
    run_dir: pathlib.Path
    """A run folder written by train/skills.py."""
    dest: pathlib.Path
    """The folder to write; it must not exist yet."""


def main(args=None) -> dict:
    cfg = cli.parse(ShipConfig, args, description=__doc__)
    source = pathlib.Path(cfg.run_dir)
    if not (source / "config.json").exists() or not (source / "checkpoints").is_dir():
        cli.fail(f"--run-dir {str(source)!r} is no run folder (config.json, checkpoints)")
    kind = cli.run_kind(source)
    if kind != "skill":
        cli.fail(f"--run-dir {str(source)!r} is {'a ' + kind + ' run' if kind else 'no readable run'}, "
                 "not a skill run: only skills are shipped")
    if pathlib.Path(cfg.dest).exists():
        cli.fail(f"--dest {str(cfg.dest)!r} exists already")
    cli.check_output(cfg.dest, "--dest")
    from jaxhrl.runs.checkpoint import SHIPPED_FROM, CheckpointError, Checkpointer

    checkpointer = Checkpointer(source / "checkpoints")
    try:
        params, step = checkpointer.restore_params_and_step()  # the newest that can be read
    except (FileNotFoundError, CheckpointError) as err:
        cli.fail(str(err))
    finally:
        checkpointer.close()
    # Written next to the destination and renamed at the end, so a kill leaves no half folder.
    dest = pathlib.Path(cfg.dest).absolute()
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name in ("config.json", "metrics.jsonl"):
        if (source / name).exists():
            shutil.copy2(source / name, tmp / name)
    shipped = Checkpointer(tmp / "checkpoints", max_to_keep=1)
    shipped.save_params(step, params, {"frames": step, SHIPPED_FROM: str(source)})
    shipped.close()
    tmp.rename(dest)
    size = sum(f.stat().st_size for f in dest.rglob("*") if f.is_file())
    line = {"run_dir": str(source), "dest": str(cfg.dest), "step": step, "bytes": size}
    return cli.print_line(line)


if __name__ == "__main__":
    main()
