"""Every benchmark of the README, run end to end as its command (benchmarks/NAME.py in a
subprocess) at the smallest budget that still goes through all of its code: each exits 0 and
ends with one strict-JSON line (no NaN or Infinity) holding its figures."""

import os
import subprocess
import sys

import pytest
from support import CACHE, ROOT, last_line

LEVEL = "BabyAI-GoToImpUnlock-v0"
ENV = {**os.environ, "JAX_PLATFORMS": "cpu", **CACHE}


def bench(name, *args, timeout=540) -> dict:  # a safety net under pytest's 600 s, not a timing check
    """benchmarks/<name>.py with ``args``: its last stdout line, parsed strictly."""
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / f"{name}.py"), *map(str, args)],
                         capture_output=True, text=True, env=ENV, timeout=timeout, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    return last_line(out.stdout)


def positive(*values):
    return all(isinstance(v, (int, float)) and v > 0 for v in values)


def test_throughput_measures_the_skill_trainer_on_a_22x22_level():
    line = bench("throughput", "--env", LEVEL, "--num-envs", 2, "--env-seconds", 0.2, "--train-updates", 1,
                 "--repeats", 1)
    assert line["env"] == LEVEL and line["repeats"] == 1
    assert positive(line["fast_env_steps_per_s"], line["train_frames_per_s"], line["learner_frames_per_s"],
                    line["grid_learner_frames_per_s"], line["grid_plan_learner_frames_per_s"], line["ratio"])


def test_planner_throughput_gives_every_figure_of_a_level():
    from jaxhrl.planner.timing import PARTS

    line = bench("planner_throughput", "--levels", LEVEL, "--frames", 64, "--eval-episodes", 2,
                 "--env-seconds", 0.3, "--act-frames", 4)
    assert line["frames"] == 64 and line["cpus"] == os.cpu_count() and line["jax"]
    level = line["levels"][LEVEL]
    assert positive(level["env_steps_per_s"], level["reset_ms"], level["skill_act"]["act_cpu_ms"],
                    level["skill_act"]["reference_cpu_ms"])
    for teacher in ("none", "bot"):
        train = level["train"][teacher]
        assert positive(train["fps"], train["interval_wall_s"]) and train["interval_frames"] == 32
        assert set(train["time_fraction"]) == {*PARTS, "other"}
        assert level["ratios"][f"train_{teacher}_over_env"] == pytest.approx(
            train["fps"] / level["env_steps_per_s"], rel=1e-3)
    assert positive(level["eval"]["dqn"]["fps"], level["eval"]["bot"]["fps"])
    assert level["eval"]["bot"]["success_rate"] > 0  # the oracle planner solves the level


def test_planner_throughput_refuses_bad_input_before_any_work():
    for args in (["--levels", "BabyAI-NoSuchLevel-v0"], ["--frames", "0"], ["--eval-episodes", "0"]):
        out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "planner_throughput.py"), *args],
                             capture_output=True, text=True, env=ENV, timeout=60)
        assert out.returncode == 2 and out.stdout == "", args
        assert len(out.stderr.strip().splitlines()) == 1 and out.stderr.startswith("error:"), out.stderr


def test_skills_evaluates_a_skill_on_its_level_and_commanded(tmp_path):
    (tmp_path / "goto").symlink_to(ROOT / "skills" / "grid" / "goto")  # one skill of the set: the same code
    line = bench("skills", "--skills-dir", tmp_path, "--episodes", 1)
    assert set(line) == {"goto"} and 0 <= line["goto"]["level"] <= 1 and 0 <= line["goto"]["small_rooms"] <= 1
    assert LEVEL in line["goto"]["commanded"]


def test_skill_act_compares_grouped_and_all_four():
    line = bench("skill_act", "--env", LEVEL, "--episodes", 2, "--repeats", 1)
    assert line["env"] == LEVEL and positive(line["grouped/fps"], line["all_four/fps"], line["act_speedup"])


def test_skill_pilot_trains_and_reports_a_candidate(tmp_path):
    # The budget is process CPU time, compiles included: enough for a few log intervals even
    # when another job shares the cores.
    line = bench("skill_pilot", "--candidates", "basic", "--cpu-seconds", 45, "--episodes", 2,
                 "--log-interval", 256, "--run-root", tmp_path)
    assert set(line["candidates"]) == {"basic"} and line["candidates"]["basic"]["frames"] > 0
    assert (tmp_path / "pilot.png").stat().st_size > 0


def test_skill_failures_probes_a_shipped_skill():
    line = bench("skill_failures", "--run-dir", ROOT / "skills" / "grid" / "goto", "--episodes", 2)
    assert line["episodes"] == 2 and {"success_rate", "faced_goal", "picked_up_another"} <= set(line)


def test_teacher_measures_the_embedded_model_against_the_oracle():
    line = bench("teacher", "--backends", "embedded", "--states", 2, "--decodes", "score")
    assert line["states"] == 2 and 0 <= line["embedded_score"]["exact"] <= 1
    assert positive(line["embedded_score"]["labels_per_s"])


def test_teacher_fps_trains_without_and_with_the_embedded_model():
    line = bench("teacher_fps", "--frames", 32, "--modes", "none", "embedded")
    assert positive(line["none"]["fps"], line["embedded"]["fps"], line["embedded_fps_ratio"])
    assert line["embedded"]["decisions"] > 0


def test_ablation_trains_and_summarises_an_arm(tmp_path):
    line = bench("ablation", "--teachers", "bot@0.6", "--seeds", 1, "--frames", 32, "--log-interval", 32,
                 "--eval-episodes", 2, "--jobs", 1, "--run-root", tmp_path)
    assert line["env"] == LEVEL and line["bot@0.6"]["seeds"] == [1] and line["bot@0.6"]["frames"] == 32


def test_figure4_quick_with_the_embedded_llm_methods(tmp_path):
    level = "BabyAI-GoToObjMazeOpen-v0"
    line = bench("figure4", "--quick", "--methods", "llm-dqn", "llm", "--levels", level,
                 "--run-root", tmp_path)
    assert set(line[level]) == {"llm-dqn", "llm"}
    assert line[level]["llm-dqn"]["frames"] == 256 and line[level]["llm"]["episodes"] == 1


def test_the_teacher_benchmark_refuses_a_model_file_that_is_not_gguf(tmp_path):
    bad = tmp_path / "model.gguf"
    bad.write_text("not a model")
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "teacher.py"), "--model-path", str(bad), "--states", "2"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1 and "GGUF" in done.stderr
