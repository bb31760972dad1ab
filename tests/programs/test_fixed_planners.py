"""The fixed planners of train/planner.py (--planner bot, human): the human planner's refusals
and end of input, the common flags, and strict JSON in the last line."""

import json
import os
import subprocess
import sys

import pytest
from support import CACHE, ROOT, last_line

from jaxhrl.env import envs, grammar
from jaxhrl.runs import cli


def test_a_last_line_holds_null_where_a_figure_is_not_finite(capsys):
    line = cli.print_line({"a": float("nan"), "b": {"c": float("inf"), "d": [1.5, -float("inf")]}, "e": "x"})
    assert line == {"a": None, "b": {"c": None, "d": [1.5, None]}, "e": "x"}
    assert last_line(capsys.readouterr().out) == line
    with pytest.raises(ValueError):
        last_line('{"a": NaN}\n')


def test_the_human_planner_says_why_it_refuses_and_stops_at_end_of_input(tmp_path):
    env = envs.make_env("BabyAI-GoToObj-v0")
    envs.quiet_reset(env, envs.eval_seed(0))
    goal = grammar.CHOICES[grammar.parse(env.unwrapped.mission.replace(" a ", " the "))]
    absent = next(c for c in grammar.CHOICES if c.skill == "goto" and c.type == goal.type and c.color != goal.color
                  and not any(o is not None and (o.type, o.color) == (c.type, c.color) for o in env.unwrapped.grid.grid))
    answers = f"{absent.text}\n{goal.text}\n"
    out = subprocess.run([sys.executable, str(ROOT / "train" / "planner.py"), "--planner", "human", "--env",
                          "BabyAI-GoToObj-v0", "--eval-episodes", "3", "--run-dir", str(tmp_path / "human"),
                          "--no-progress"], input=answers, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "JAX_PLATFORMS": "cpu", **CACHE})
    assert out.returncode == 0, out.stderr[-2000:]
    assert f"there is no {absent.color} {absent.type} on the grid" in out.stdout
    err = out.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("end of input: the human planner stopped in episode"), err
    line = last_line(out.stdout)  # strict: the teacher's latency and token figures are null, not NaN
    assert line["stopped"] == "end of input" and 1 <= line["episodes_begun"] <= 3
    assert "success_rate" not in line and line["teacher/prompt_tokens"] is None


@pytest.mark.slow
def test_the_bot_planner_takes_the_common_flags(capsys):
    from jaxhrl.programs import planner

    line = planner.main(["--planner", "bot", "--env", "BabyAI-GoToObj-v0", "--eval-episodes", "2", "--no-progress"])
    assert last_line(capsys.readouterr().out) == line and line["episodes"] == 2
    assert json.dumps(line, allow_nan=False)
