"""The README's headline table is the one generated from docs/figure4/results.json."""

import json
import subprocess
import sys

from support import ROOT


def test_the_readme_headline_table_is_the_one_results_json_gives():
    from jaxhrl.benchmarks.figure4 import headline

    rows = json.loads((ROOT / "docs" / "figure4" / "results.json").read_text())
    shown = headline.readme_table((ROOT / "README.md").read_text())
    assert shown is not None, "README.md has no headline table between its marker lines"
    assert shown == headline.headline_table(rows), (
        "README.md's headline table differs from docs/figure4/results.json: "
        "run python -m jaxhrl.benchmarks.figure4.headline --write")


def test_a_changed_figure_is_caught_and_write_repairs_it(tmp_path):
    from jaxhrl.benchmarks.figure4 import headline

    rows = json.loads((ROOT / "docs" / "figure4" / "results.json").read_text())
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{headline.BEGIN}\n{headline.headline_table(rows)}{headline.END}\n\nafter\n")
    rows[0]["success"]["mean"] += 0.1
    results = tmp_path / "results.json"
    results.write_text(json.dumps(rows))
    assert headline.readme_table(readme.read_text()) != headline.headline_table(rows)
    out = headline.main(["--results", str(results), "--readme", str(readme), "--write"])
    assert out["differs"] and out["written"]
    text = readme.read_text()
    assert headline.readme_table(text) == headline.headline_table(rows)
    assert text.startswith("# x\n\n") and text.endswith(f"{headline.END}\n\nafter\n")


def test_bad_input_is_one_line_exit_2(tmp_path):
    (tmp_path / "README.md").write_text("no table here\n")
    for args in (["--results", str(tmp_path / "missing.json")], ["--readme", str(tmp_path / "README.md")]):
        out = subprocess.run([sys.executable, "-m", "jaxhrl.benchmarks.figure4.headline", *args], cwd=ROOT,
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
