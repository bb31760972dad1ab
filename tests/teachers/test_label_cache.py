"""Cache logic of LLMTeacher with a scripted backend (real backends: tests/test_llm_server.py)."""

import sqlite3
import threading
import time

import numpy as np
import pytest

from jaxhrl.env import grammar
from jaxhrl.env.envs import make_env, quiet_reset
from jaxhrl.teachers import answers
from jaxhrl.teachers.backends import BackendError, BackendTimeout, Completion, RateLimited
from jaxhrl.teachers.cache import LLMConfig, LLMTeacher
from jaxhrl.teachers.base import stats_of


class ScriptedBackend:
    """Answers the mission itself (GoToObj missions are goals). ``gate``: calls wait for it;
    ``script``: exceptions or texts returned by the first calls, in order."""

    name = "scripted"

    def __init__(self, gate=None, script=()):
        self.gate, self.script, self.calls, self.entered = gate, list(script), [], threading.Event()

    def complete(self, system, user, timeout=None):
        self.calls.append(user)
        self.entered.set()
        if self.gate is not None:
            self.gate.wait(10)
        if self.script:
            step = self.script.pop(0)
            if isinstance(step, BaseException):
                raise step
            return Completion(step, 10, 0.01)
        mission = user.rsplit("Your mission is: ", 1)[1].split("\n")[0].rstrip(".")
        return Completion(answers.answer_text(grammar.parse(mission)), 10, 0.01)

    def close(self):
        pass


def states(n, env_id="BabyAI-GoToObj-v0"):
    for seed in range(n):
        env = make_env(env_id)
        quiet_reset(env, seed)
        yield env


@pytest.fixture
def teacher_factory(tmp_path):
    made = []

    def make(backend, **config):
        t = LLMTeacher(backend, str(tmp_path / "labels.sqlite"), LLMConfig(**{"backoff": 0.01, **config}))
        made.append(t)
        return t

    yield make
    for t in made:
        if t._threads[0].is_alive():
            t.backend.gate = None
            t.close()


def test_observe_never_waits_for_the_backend(teacher_factory):
    gate = threading.Event()
    teacher = teacher_factory(ScriptedBackend(gate))
    envs = list(states(40))
    times, keys = [], []
    for env in envs:
        start = time.perf_counter()
        keys.append(teacher.observe(env))
        times.append(time.perf_counter() - start)
    assert np.median(times) < 2e-3 and max(times) < 0.05  # rendering + hashing + put_nowait only
    labels, has = teacher.lookup(np.array(keys))
    assert not has.any() and (labels == -1).all()
    gate.set()
    assert teacher.drain(timeout=10)
    labels, has = teacher.lookup(np.array(keys))
    assert has.all()
    assert [grammar.CHOICES[i].text for i in labels] == [env.mission for env in envs]
    # States the areas text cannot tell apart share a key: one label each.
    assert stats_of(teacher)["labels"] == len(set(keys)) and stats_of(teacher)["misses"] == 40


def test_identical_states_are_asked_once(teacher_factory):
    gate = threading.Event()
    backend = ScriptedBackend(gate)
    teacher = teacher_factory(backend)
    env = next(states(1))
    keys = {teacher.observe(env) for _ in range(10)}
    twin = next(states(1))  # another env object in the same state: same text, same key
    keys.add(teacher.observe(twin))
    gate.set()
    teacher.drain(timeout=10)
    assert len(keys) == 1 and len(backend.calls) == 1
    teacher.observe(env)
    stats = stats_of(teacher)
    assert stats["queued"] == 1 and stats["hits"] == 1 and stats["misses"] == 11
    env.mission = "go to the red ball"  # same grid, another mission: another question
    assert teacher.observe(env) not in keys


def test_query_false_only_looks(teacher_factory):
    backend = ScriptedBackend()
    teacher = teacher_factory(backend)
    teacher.observe(next(states(1)), query=False)
    teacher.drain(timeout=5)
    assert backend.calls == [] and stats_of(teacher)["queued"] == 0


def test_labels_persist_across_a_reopen_and_are_committed_one_by_one(teacher_factory, tmp_path):
    envs = list(states(5))
    first = teacher_factory(ScriptedBackend())
    keys = np.array([first.observe(env) for env in envs])
    first.drain(timeout=10)
    # Already committed while the teacher is open (a kill now loses nothing).
    with sqlite3.connect(tmp_path / "labels.sqlite") as db:
        assert db.execute("SELECT COUNT(*) FROM labels").fetchone() == (5,)
    first.close()
    backend = ScriptedBackend()
    second = teacher_factory(backend)
    assert stats_of(second)["reused"] == 5
    labels, has = second.lookup(keys)
    assert has.all()
    assert [second.observe(env) for env in envs] == list(keys)
    second.drain(timeout=5)
    assert backend.calls == [] and stats_of(second)["hits"] == 5
    assert second.ask(envs[0]) == labels[0] and backend.calls == []


def test_another_teacher_identity_is_refused(tmp_path):
    LLMTeacher(ScriptedBackend(), str(tmp_path / "l.sqlite"), LLMConfig(state="rooms", compact=True)).close()
    for other in (LLMConfig(state="rooms", compact=False), LLMConfig(state="areas")):
        with pytest.raises(ValueError, match="labels of another teacher"):
            LLMTeacher(ScriptedBackend(), str(tmp_path / "l.sqlite"), other)


def test_full_queue_drops_and_counts(teacher_factory):
    gate = threading.Event()
    backend = ScriptedBackend(gate)
    teacher = teacher_factory(backend, queue_size=2)
    envs = list(states(6))
    teacher.observe(envs[0])
    assert backend.entered.wait(5)  # the worker holds job 0; the queue is empty again
    for env in envs[1:]:
        teacher.observe(env)
    stats = stats_of(teacher)
    assert stats["queued"] == 3 and stats["dropped"] == 3
    gate.set()
    teacher.drain(timeout=10)
    assert stats_of(teacher)["labels"] == 3
    teacher.observe(envs[5])  # a dropped state is asked again when seen again
    teacher.drain(timeout=10)
    assert stats_of(teacher)["labels"] == 4


def test_invalid_answers_are_stored_as_no_label(teacher_factory):
    backend = ScriptedBackend(script=['{"goal": "go to the pink ball"}', "not json at all"])
    teacher = teacher_factory(backend)
    envs = list(states(2))
    keys = np.array([teacher.observe(env) for env in envs])
    teacher.drain(timeout=10)
    labels, has = teacher.lookup(keys)
    assert not has.any() and (labels == -1).all()
    assert stats_of(teacher)["invalid"] == 2 and stats_of(teacher)["labels"] == 0
    for env in envs:  # answered is answered: not asked again
        teacher.observe(env)
    teacher.drain(timeout=5)
    assert len(backend.calls) == 2 and stats_of(teacher)["hits"] == 2
    assert teacher.ask(envs[0]) is None


def test_retries_then_success(teacher_factory):
    backend = ScriptedBackend(script=[BackendError("HTTP 500"), BackendTimeout("slow")])
    teacher = teacher_factory(backend, retries=2)
    key = teacher.observe(next(states(1)))
    teacher.drain(timeout=10)
    stats = stats_of(teacher)
    assert (stats["errors"], stats["timeouts"], stats["labels"], stats["requests"]) == (1, 1, 1, 3)
    assert teacher.lookup(np.array([key]))[1].all()


def test_retry_after_is_honoured(teacher_factory):
    backend = ScriptedBackend(script=[RateLimited("429", retry_after=0.3)])
    teacher = teacher_factory(backend, retries=1, backoff=0.0)
    start = time.monotonic()
    teacher.observe(next(states(1)))
    teacher.drain(timeout=10)
    assert time.monotonic() - start >= 0.3
    assert stats_of(teacher)["rate_limited"] == 1 and stats_of(teacher)["labels"] == 1


def test_failed_state_is_not_stored_and_can_be_asked_again(teacher_factory):
    backend = ScriptedBackend(script=[BackendError("down")] * 2)
    teacher = teacher_factory(backend, retries=1)
    env = next(states(1))
    teacher.observe(env)
    teacher.drain(timeout=10)
    assert stats_of(teacher)["failed"] == 1 and stats_of(teacher)["stored"] == 0
    teacher.observe(env)
    teacher.drain(timeout=10)
    assert stats_of(teacher)["labels"] == 1


def test_circuit_breaker_stops_sending_then_half_opens(teacher_factory):
    backend = ScriptedBackend(script=[BackendError("down")] * 3)
    teacher = teacher_factory(backend, retries=0, breaker_failures=3, breaker_cooldown=0.5)
    envs = list(states(6))
    for env in envs[:3]:
        teacher.observe(env)
    teacher.drain(timeout=10)
    stats = stats_of(teacher)
    assert stats["breaker_open"] == 1 and stats["errors"] == 3 and stats["breaker_trips"] == 1
    for env in envs[3:]:
        teacher.observe(env)  # dropped at the door while open: nothing is sent
    assert stats_of(teacher)["dropped_breaker"] == 3 and len(backend.calls) == 3
    assert teacher.ask(envs[3]) is None and len(backend.calls) == 3
    time.sleep(0.6)
    teacher.observe(envs[3])  # half-open: this one goes through, succeeds, and closes the breaker
    teacher.drain(timeout=10)
    assert stats_of(teacher)["labels"] == 1 and stats_of(teacher)["breaker_open"] == 0


def test_ask_blocks_for_an_answer_and_stores_it(teacher_factory):
    backend = ScriptedBackend()
    teacher = teacher_factory(backend)
    env = next(states(1))
    choice = teacher.ask(env, timeout=5)
    assert grammar.CHOICES[choice].text == env.mission
    labels, has = teacher.lookup(np.array([teacher.observe(env)]))
    assert has.all() and labels[0] == choice and len(backend.calls) == 1


def test_stats_are_floats_with_latency(teacher_factory):
    teacher = teacher_factory(ScriptedBackend())
    for env in states(3):
        teacher.observe(env)
    teacher.drain(timeout=10)
    stats = stats_of(teacher)
    assert all(isinstance(v, float) for v in stats.values())
    assert stats["latency_p50"] == pytest.approx(0.01) and stats["prompt_tokens"] == 10
    assert stats["labels_per_s"] > 0


def test_a_failing_label_file_is_counted_and_the_worker_survives(teacher_factory):
    teacher = teacher_factory(ScriptedBackend())
    envs = list(states(2))
    put = teacher.store.put

    def disk_full(*args):
        raise OSError("disk full")

    teacher.store.put = disk_full
    teacher.observe(envs[0])
    teacher.drain(timeout=10)
    assert stats_of(teacher)["errors"] == 1
    teacher.store.put = put
    teacher.observe(envs[1])
    teacher.drain(timeout=10)
    assert stats_of(teacher)["labels"] == 1
