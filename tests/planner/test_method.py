"""The LLM-augmented planner (the method) with the real embedded LLM: labels flow in without the
loop waiting, and evaluation never asks the LLM."""

import json
import sqlite3

import pytest

from jaxhrl.nets.planner import PlannerNetConfig
from jaxhrl.planner import dqn
from jaxhrl.planner import training as planner_training
from jaxhrl.planner.config import PlannerTrainConfig

TINY = dict(env="BabyAI-GoToObj-v0", num_envs=4, log_interval=256, eval_episodes=2, progress=False,
            query_interval=16, dqn=dqn.DQNConfig(warmup=4, batch_size=8),
            net=PlannerNetConfig(embed=8, cell=8, goal=16, word_embed=8, hidden=32))
ASKED = ("hits", "misses", "queued", "dropped", "dropped_breaker")  # moved only by observe()/ask()


@pytest.mark.slow
def test_llm_teacher_trains_without_waiting_and_evaluation_never_asks_it(tmp_path, monkeypatch):
    teachers, evaluations = [], []
    make_teacher = planner_training.make_teacher

    def recording_make_teacher(kind, llm, run_dir, **options):
        teachers.append(make_teacher(kind, llm, run_dir, **options))
        return teachers[-1]

    real_evaluate = planner_training.evaluate_planner

    def checked_evaluate(*args, **kwargs):
        before = {k: teachers[0].stats()[f"teacher/{k}"] for k in ASKED}
        out = real_evaluate(*args, **kwargs)
        after = {k: teachers[0].stats()[f"teacher/{k}"] for k in ASKED}
        evaluations.append(before == after)
        return out

    monkeypatch.setattr(planner_training, "make_teacher", recording_make_teacher)
    monkeypatch.setattr(planner_training, "evaluate_planner", checked_evaluate)
    cfg = PlannerTrainConfig(run_dir=tmp_path / "run", teacher="llm", frames=768, **TINY)
    last = planner_training.train(cfg)

    assert evaluations == [True, True, True]  # three evaluations, none touched the teacher
    assert last["teacher/queued"] >= 1 and last["teacher/invalid"] == 0
    # observe/lookup are all the loop calls; rendering a state costs ~0.4 ms, a label seconds
    assert last["teacher/blocked_s"] < 0.05 * last["teacher/queued"] + 1.0
    lines = [json.loads(ln) for ln in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert all("teacher/label_fraction" in ln and "teacher/hit_rate" in ln for ln in lines)
    with sqlite3.connect(tmp_path / "run" / "llm_labels.sqlite") as db:  # labels persisted in the run dir
        assert db.execute("select count(*) from sqlite_master").fetchone()[0] >= 1
