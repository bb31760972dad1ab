"""The advice table from run folders: seed means at the columns, the final interval, the worst gap
to the baseline, and the resolution estimate; bad input: one line, exit 2."""

import json
import subprocess
import sys

import numpy as np
import pytest
from support import ROOT, last_line

from jaxhrl.benchmarks import advice_table
from jaxhrl.benchmarks.statistics import bootstrap_ci95


def _run(folder, successes, step=50_000):
    folder.mkdir(parents=True)
    lines = [{"frames": step * (i + 1), "fps": 1.0, "eval/success_rate": s} for i, s in enumerate(successes)]
    lines.insert(1, {"frames": 60_000, "fps": 1.0})  # a line without an evaluation
    (folder / "metrics.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))


def _spec(tmp_path, rows):
    path = tmp_path / "docs" / "table.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"columns": [50_000, 100_000, 150_000], "rows": rows}))
    return path


def test_the_rows_hold_seed_means_the_final_interval_and_the_worst_gap(tmp_path, capsys):
    base = [[0.2, 0.5, 0.8], [0.4, 0.5, 0.6], [0.3, 0.8, 0.7]]
    taught = [[0.6, 0.4, 0.9], [0.6, 0.5]]  # the second seed stopped at 100k
    for s, curve in enumerate(base, 1):
        _run(tmp_path / "runs" / f"dqn-s{s}", curve)
    for s, curve in enumerate(taught, 1):
        _run(tmp_path / "runs" / f"llm-s{s}", curve)
    spec = _spec(tmp_path, [{"advice": "pure DQN", "teacher": "none", "runs": [f"../runs/dqn-s{s}" for s in (1, 2, 3)]},
                            {"advice": "x", "teacher": "llm", "runs": ["../runs/llm-s1", "../runs/llm-s2"]}])
    line = advice_table.main(["--rows", str(spec), "--draws", "2000"])
    printed = capsys.readouterr().out.splitlines()
    pure, llm = line["rows"]
    assert pure["at"] == pytest.approx({"50000": 0.3, "100000": 0.6, "150000": 0.7}) and pure["worst_gap"] is None
    lo, hi = bootstrap_ci95([0.8, 0.6, 0.7])
    assert pure["final_ci95"] == pytest.approx([lo, hi])
    # only the frames both seeds have; the gap from 100k on: 0.45 - 0.6
    assert llm["last_frames"] == 100_000 and llm["final"] == pytest.approx(0.45)
    assert llm["worst_gap"] == pytest.approx(-0.15) and llm["seeds"] == ["1", "2"]
    # how often pure DQN's curves, two seeds against three, fall as low over 100k frames
    repeat = advice_table.repeat_worst_gaps(np.array(base)[:, 1:2], 2000, 2)
    assert llm["repeat_share"] == pytest.approx((repeat <= -0.15 + 1e-9).mean())
    assert printed[3] == ("| x | llm | 1, 2 | 0.60 | 0.45 | - | 0.450 [0.400, 0.500] (at 100k) | -0.15 | "
                          f"{llm['repeat_share']:.0%} |")
    repeat = line["baseline_repeat"]
    assert repeat["seeds"] == 3 and repeat["median_worst_gap"] < 0 and 0 < repeat["within_tolerance"] < 1
    assert json.loads(printed[-1]) == line


def test_a_repeat_of_seeds_that_agree_everywhere_has_no_gap():
    values = np.array([[0.5, 0.7], [0.5, 0.7], [0.5, 0.7]])
    assert np.all(advice_table.repeat_worst_gaps(values, 100) == 0)


def test_the_archived_table_of_the_results_page_is_what_the_command_makes():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "advice_table.py")],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    last_line(out.stdout)
    table = [x for x in out.stdout.splitlines() if x.startswith("|")]
    results = (ROOT / "docs" / "results.md").read_text().splitlines()
    assert any(results[i:i + len(table)] == table for i in range(len(results))), "docs/results.md's table differs"


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    bad = _spec(tmp_path, [{"advice": "pure DQN", "teacher": "none", "runs": ["../no-such-run"]}])
    for args in (["--rows", str(tmp_path / "missing.json")], ["--rows", str(bad)], ["--draws", "0"]):
        out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "advice_table.py"), *args],
                             capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert out.returncode == 2 and out.stdout == "", args
        assert len(out.stderr.strip().splitlines()) == 1 and out.stderr.startswith("error:"), out.stderr
