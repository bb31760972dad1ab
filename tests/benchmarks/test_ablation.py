"""benchmarks/ablation.py's summary: the same bootstrap interval over seeds as Figure 4's."""

import json

import pytest


def test_the_summary_gives_each_arm_its_mean_and_bootstrap_interval(tmp_path):
    from jaxhrl.benchmarks import ablation
    from jaxhrl.benchmarks.statistics import seed_statistics

    cfg = ablation.AblationConfig(teachers=("none", "bot@0.6"), seeds=(1, 2, 3), run_root=tmp_path)
    for arm, base in (("none", 0.2), ("bot-p0.6", 0.5)):
        for seed in cfg.seeds:
            lines = [{"frames": f, "eval/success_rate": base + 0.1 * seed * f / 512, "eval/return_mean": base / 2,
                      "fps": 100.0} for f in (256, 512)]
            (tmp_path / f"{arm}-s{seed}").mkdir()
            (tmp_path / f"{arm}-s{seed}" / "metrics.jsonl").write_text("".join(json.dumps(ln) + "\n" for ln in lines))
    summary = ablation.summarise(cfg)
    dial = summary["bot@0.6"]
    assert dial["success_rate"] == pytest.approx([0.6, 0.7, 0.8]) and dial["success_rate_mean"] == pytest.approx(0.7)
    assert dial["success_rate_ci95"] == seed_statistics([0.6, 0.7, 0.8])["ci95"]
    lo, hi = dial["success_rate_ci95"]
    assert 0.6 - 1e-9 <= lo < 0.7 < hi <= 0.8 + 1e-9
    table = ablation.table(summary)
    assert f"| bot@0.6 | 3 | 512 | 0.700 [{lo:.3f}, {hi:.3f}] |" in table
    ablation.plot(summary, tmp_path / "ablation.png", cfg.env)
    assert (tmp_path / "ablation.png").stat().st_size > 0


@pytest.mark.parametrize("arm, flags, folder", [
    ("mission", ("--teacher", "mission"), "mission"),
    ("mission+q-filter", ("--teacher", "mission", "--advice", "q-filter"), "mission-q-filter"),
    ("bot@0.6+select", ("--teacher", "bot", "--bot-accuracy", "0.6", "--advice", "select"), "bot-p0.6-select"),
])
def test_an_arm_names_its_teacher_and_how_its_labels_reach_the_dqn(arm, flags, folder):
    from jaxhrl.benchmarks import ablation

    assert ablation.check_arm(arm) and ablation.arm_args(arm) == flags and ablation.arm_dir(arm) == folder


@pytest.mark.parametrize("arm", ["none+q-filter", "mission+shout", "bot@2", "oracle"])
def test_arms_outside_the_grammar_are_refused(arm):
    from jaxhrl.benchmarks import ablation

    assert not ablation.check_arm(arm)
