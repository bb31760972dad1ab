"""Every numeric option of every program is range-checked: a value outside its range is one line
on stderr naming the option, exit code 2, before anything is written; every default is inside."""

import dataclasses
import json
import math
import pathlib
import types
import typing

import pytest

from jaxhrl.runs import cli
from jaxhrl.runs import config as run_config
from jaxhrl.runs import ranges


def programs():
    from jaxhrl.benchmarks import (ablation, figure4, planner_throughput, skill_failures, skills, teacher, teacher_fps,
                                   throughput)
    from jaxhrl.planner.config import FixedPlannerConfig, PlannerTrainConfig
    from jaxhrl.programs import eval_planner, eval_skill
    from jaxhrl.skills.config import FlatTrainConfig, SkillTrainConfig

    # (config class, the arguments it needs besides the one under test)
    return {
        "skills": (SkillTrainConfig, ["--skill", "goto", "--run-dir", "x"]),
        "flat": (FlatTrainConfig, ["--env", "BabyAI-GoToObj-v0", "--run-dir", "x"]),
        "planner": (PlannerTrainConfig, []),
        "fixed-planner": (FixedPlannerConfig, ["--planner", "bot"]),
        "eval-skill": (eval_skill.EvalConfig, ["--run-dir", "x"]),
        "eval-planner": (eval_planner.EvalConfig, ["--run-dir", "x"]),
        "skill-failures": (skill_failures.Args, ["--run-dir", "x"]),
        "bench-skills": (skills.Args, []),
        "bench-throughput": (throughput.Args, []),
        "bench-figure4": (figure4.Figure4Config, []),
        "bench-ablation": (ablation.AblationConfig, []),
        "bench-teacher": (teacher.Args, []),
        "bench-teacher-fps": (teacher_fps.TeacherFpsConfig, []),
        "bench-planner-throughput": (planner_throughput.PlannerThroughputArgs, []),
    }


def numeric_options(cls, prefix=""):
    """(flag, field type, range) of every int or float option of ``cls``, nested configs included."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if typing.get_origin(tp) in (typing.Union, types.UnionType) and len(args) == 1:
            tp = args[0]
        flag = f"{prefix}{f.name.replace('_', '-')}"
        if dataclasses.is_dataclass(tp):
            yield from numeric_options(tp, f"{flag}.")
        elif tp in (int, float) or (typing.get_origin(tp) is tuple and typing.get_args(tp)[0] in (int, float)):
            yield flag, tp, ranges.range_of(cls, f)


def outside(allowed: ranges.Range):
    """A value just outside ``allowed`` (NaN where every finite number is allowed)."""
    if allowed.low is not None:
        return allowed.low - 1 if allowed.closed_low else allowed.low
    if allowed.high is not None:
        return allowed.high + 1
    return math.nan


CASES = [(name, flag, outside(allowed)) for name, (cls, _) in programs().items()
         for flag, tp, allowed in numeric_options(cls)]


def test_every_program_has_numeric_options_and_its_defaults_are_in_range():
    assert len(CASES) > 100
    for cls, needed in programs().values():
        cfg = cli.parse(cls, needed)
        ranges.check_ranges(cfg)  # raises on a default outside its range


@pytest.mark.parametrize("program,flag,value", CASES, ids=[f"{p}:{f}" for p, f, _ in CASES])
def test_a_number_outside_its_range_is_one_line_and_exit_2(capsys, program, flag, value):
    cls, needed = programs()[program]
    text = str(int(value)) if isinstance(value, float) and value.is_integer() else str(value)
    with pytest.raises(SystemExit) as exit_:
        cli.parse(cls, [*needed, f"--{flag}", text])
    err = capsys.readouterr().err.strip()
    assert exit_.value.code == 2 and len(err.splitlines()) == 1 and f"--{flag}" in err, err


@pytest.mark.parametrize("args,needle", [
    (["--dqn.batch-size", "0"], "--dqn.batch-size"),
    (["--llm.workers", "0"], "--llm.workers"),
    (["--llm.timeout", "-1"], "--llm.timeout"),
    (["--gamma", "nan"], "--gamma"),
    (["--dqn.warmup", "100", "--dqn.buffer-size", "10"], "--dqn.warmup"),
    (["--planner", "bot", "--eval-episodes", "0"], "--eval-episodes"),
    (["--explore-advice", "1.5"], "--explore-advice"),
    (["--teacher", "none", "--explore-advice", "0.5"], "--explore-advice"),
])
def test_the_planner_program_writes_nothing_for_a_bad_number(tmp_path, capsys, args, needle):
    from jaxhrl.programs import planner

    with pytest.raises(SystemExit) as exit_:
        planner.main([*args, "--run-dir", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert exit_.value.code == 2 and len(err.splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("args,needle", [
    (["--ppo.recurrence", "0"], "--ppo.recurrence"),
    (["--ppo.minibatches", "0"], "--ppo.minibatches"),
    (["--imitation.frames", "256", "--imitation.minibatches", "3"], "--imitation.minibatches"),
])
def test_the_skill_program_writes_nothing_for_a_bad_number(tmp_path, capsys, args, needle):
    from jaxhrl.programs import skills

    with pytest.raises(SystemExit) as exit_:
        skills.main(["--skill", "goto", "--env", "BabyAI-GoToObj-v0", *args, "--run-dir", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert exit_.value.code == 2 and len(err.splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "out").exists()


def test_a_saved_config_with_a_number_out_of_range_is_a_config_error(tmp_path):
    from jaxhrl.planner.config import PlannerTrainConfig

    run_config.save(PlannerTrainConfig(run_dir=pathlib.Path(tmp_path)), tmp_path)
    data = run_config.load_json(tmp_path)
    data["dqn"]["batch_size"] = 0
    (tmp_path / "config.json").write_text(json.dumps(data))
    with pytest.raises(run_config.ConfigError, match="dqn.batch_size must be positive"):
        run_config.load(PlannerTrainConfig, tmp_path)


def test_a_run_saved_with_a_removed_option_loads_if_it_had_the_value_left_and_else_says_why(tmp_path):
    from jaxhrl.planner.config import PlannerTrainConfig

    data = run_config.to_json(PlannerTrainConfig())
    data["label_lag_s"], data["dqn"]["target_period"] = -1.0, 0  # what every run saved before their removal had
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert run_config.load(PlannerTrainConfig, tmp_path) == PlannerTrainConfig()
    data["dqn"]["target_period"] = 100
    (tmp_path / "config.json").write_text(json.dumps(data))
    with pytest.raises(run_config.ConfigError, match="target_period is 100: that option is gone"):
        run_config.load(PlannerTrainConfig, tmp_path)
