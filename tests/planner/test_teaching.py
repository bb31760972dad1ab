"""The training loop's side of the teacher: bounded-lag waits and the decision label fraction,
over the real label cache with a scripted backend that answers when a test lets it."""

import threading
import time
import types

import numpy as np

from jaxhrl.env import grammar
from jaxhrl.env.envs import make_env, quiet_reset
from jaxhrl.planner.config import PlannerTrainConfig
from jaxhrl.planner.teaching import Teaching as _Teaching
from jaxhrl.teachers import answers
from jaxhrl.teachers.backends import Completion
from jaxhrl.teachers.cache import LLMConfig, LLMTeacher


class GatedBackend:
    name = "gated"

    def __init__(self):
        self.gate = threading.Event()

    def complete(self, system, user, timeout=None):
        self.gate.wait(10)
        mission = user.rsplit("Your mission is: ", 1)[1].split("\n")[0].rstrip(".")
        return Completion(answers.answer_text(grammar.parse(mission)), 10, 0.01)

    def close(self):
        pass


def runner_of(n):
    envs = []
    for seed in range(n):
        env = make_env("BabyAI-GoToObj-v0")
        quiet_reset(env, seed)
        envs.append(env)
    return types.SimpleNamespace(vec=types.SimpleNamespace(envs=envs))


def test_bounded_lag_waits_only_past_the_bound(tmp_path):
    backend = GatedBackend()
    teacher = LLMTeacher(backend, str(tmp_path / "l.sqlite"), LLMConfig(state="rooms"))
    cfg = PlannerTrainConfig(num_envs=1, query_interval=1, label_lag_frames=2)
    teaching = _Teaching(teacher, cfg)
    runner = runner_of(1)
    teaching.offer(runner, [0], np.array([0]))
    start = time.perf_counter()
    teaching.bound_lag(np.array([1]))  # lag 1 < 2: the loop goes on
    assert time.perf_counter() - start < 0.05 and teaching.waits == 0
    threading.Timer(0.3, backend.gate.set).start()
    teaching.bound_lag(np.array([2]))  # lag 2: waits for the label
    assert teaching.waits == 1 and teaching.wait_s >= 0.25
    assert teacher.lookup(teaching.keys[:1])[1][0]
    stats = teaching.pop_stats()
    assert stats["teacher/decision_label_fraction"] == 1.0 and stats["teacher/decisions"] == 1
    teacher.close()


def test_default_mode_never_waits(tmp_path):
    backend = GatedBackend()
    teacher = LLMTeacher(backend, str(tmp_path / "l.sqlite"), LLMConfig(state="rooms"))
    teaching = _Teaching(teacher, PlannerTrainConfig(num_envs=2, query_interval=1))
    runner = runner_of(2)
    teaching.offer(runner, [0, 1], np.array([0, 0]))
    start = time.perf_counter()
    teaching.bound_lag(np.array([10**6, 10**6]))
    assert time.perf_counter() - start < 0.05 and teaching.waits == 0
    assert teaching.pop_stats()["teacher/decision_label_fraction"] == 0.0
    backend.gate.set()
    teacher.close()


def test_once_the_teacher_is_not_heard_no_query_is_sent_and_the_queued_ones_are_dropped(tmp_path):
    backend = GatedBackend()
    teacher = LLMTeacher(backend, str(tmp_path / "l.sqlite"), LLMConfig(state="rooms", workers=1))
    teaching = _Teaching(teacher, PlannerTrainConfig(num_envs=3, query_interval=1))
    runner = runner_of(3)
    teaching.offer(runner, [0, 1], np.array([0, 0]))
    deadline = time.monotonic() + 10
    while teacher.stats()["teacher/requests"] < 1 and time.monotonic() < deadline:
        time.sleep(0.01)  # until the one worker has taken the first query (it waits at the gate with it)
    teaching.offer(runner, [0, 1, 2], np.array([1, 1, 1]), querying=False)
    stats = teacher.stats()
    assert (stats["teacher/queued"], stats["teacher/cancelled"], stats["teacher/pending"]) == (2, 1, 1)
    assert teaching.pop_stats()["teacher/decisions"] == 5
    backend.gate.set()  # the request in flight still finishes and is kept
    assert teacher.drain(5) and teacher.stats()["teacher/labels"] == 1
    teacher.close()
