"""benchmarks/near_ties.py: where a tiebreak run's teacher decides, by the states' best Q-value."""

import os
import subprocess
import sys

import numpy as np
import pytest
from support import CACHE, ROOT, last_line
from support import run as cli_run

from jaxhrl.benchmarks.near_ties import BANDS, near_ties

TINY = ["--env", "BabyAI-GoToObj-v0", "--num-envs", "4", "--log-interval", "256", "--eval-episodes", "2",
        "--no-progress", "--dqn.warmup", "4", "--dqn.batch-size", "8", "--net.embed", "8", "--net.cell", "8",
        "--net.hidden", "32", "--net.goal", "16", "--net.word-embed", "8", "--frames", "256"]


def test_near_ties_splits_the_states_by_their_best_q_value():
    best = np.array([0.02, 0.05, 0.2, 0.9])
    gap = np.array([0.01, 0.0, 0.04, 0.04])
    out = near_ties(best, gap, np.array([30, 20, 5, 2]), 0.05)
    assert out["near_absolute"] == 1.0  # every gap is within 0.05
    assert out["near_relative"] == 0.5  # 0.0 <= 0.0025 and 0.04 <= 0.045; 0.01 > 0.001, 0.04 > 0.01
    low, mid, _, _, high = out["bands"]
    assert len(out["bands"]) == len(BANDS) and low["share"] == 0.5 and low["best_q_from"] is None
    assert (low["near_relative"], low["choices_within_delta"]) == (0.5, 25.0)
    assert mid["near_relative"] == 0.0 and high["near_relative"] == 1.0


@pytest.mark.slow
def test_near_ties_reads_a_tiebreak_run_and_refuses_other_runs(tmp_path):
    from jaxhrl.planner.config import PlannerTrainConfig
    from jaxhrl.runs import config as run_config

    taught, pure = tmp_path / "taught", tmp_path / "pure"
    out = cli_run("planner.py", *TINY, "--teacher", "mission", "--run-dir", str(taught), timeout=600)
    assert out.returncode == 0, out.stderr
    pure.mkdir()
    run_config.save(PlannerTrainConfig(teacher="none", run_dir=pure), pure)  # pure DQN: no prior to read
    bench = [sys.executable, str(ROOT / "benchmarks" / "near_ties.py")]
    env = {**os.environ, "JAX_PLATFORMS": "cpu", **CACHE}
    out = subprocess.run([*bench, "--run-dir", str(taught), "--states", "8", "--recent", "16"],
                         capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr
    line = last_line(out.stdout)
    assert line["frames"] == 256 and line["states"] == 8 and 0.0 <= line["near_relative"] <= line["near_absolute"] <= 1
    assert sum(band["share"] for band in line["bands"]) == pytest.approx(1.0)
    for args in (["--run-dir", str(pure)], ["--run-dir", str(taught), "--states", "0"]):
        out = subprocess.run([*bench, *args], capture_output=True, text=True, timeout=300, env=env)
        assert out.returncode == 2 and out.stdout == "" and len(out.stderr.strip().splitlines()) == 1, out.stderr
