"""The skill folders shipped in skills/ stay small enough to ship."""

import pathlib

import pytest

SKILLS = pathlib.Path(__file__).resolve().parents[2] / "skills"
FOLDERS = sorted(p.parent for p in SKILLS.rglob("config.json"))
LIMIT = 8 * 1024 * 1024  # bytes a shipped skill may take


@pytest.mark.parametrize("folder", FOLDERS, ids=[str(p.relative_to(SKILLS)) for p in FOLDERS])
def test_a_shipped_skill_has_one_checkpoint_and_fits_the_limit(folder):
    steps = [p for p in (folder / "checkpoints").iterdir() if p.is_dir()]
    assert len(steps) == 1, steps  # the final checkpoint only
    size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())
    assert size <= LIMIT, f"{folder}: {size} bytes"


def test_the_shipped_sets_are_found():
    assert len(FOLDERS) >= 8  # the partial-view set and the whole-grid set at least
