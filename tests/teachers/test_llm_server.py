"""The LLM teacher over real parts: llama.cpp's OpenAI-compatible server on loopback and the
embedded model label real BabyAI states; a misbehaving HTTP server checks that every fault is
counted and that the consumer never blocks."""

import contextlib
import http.server
import json
import os
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from support import ROOT

from jaxhrl.env import grammar
from jaxhrl.env.envs import make_env, quiet_reset
from jaxhrl.teachers import answers, areas, prompt
from jaxhrl.teachers.backends import BackendError, BackendTimeout, EndOfInput, OpenAIBackend, RateLimited
from jaxhrl.teachers.cache import LLMConfig, LLMTeacher
from jaxhrl.teachers.base import stats_of
from jaxhrl.teachers.factory import make_llm_teacher
from jaxhrl.teachers.server import local_llama_server


def level_states(env_id, seeds):
    out = []
    for seed in seeds:
        env = make_env(env_id)
        quiet_reset(env, seed)
        out.append(env)
    return out


# ------------------------------------------------------------------ a misbehaving server


class FaultServer:
    """An OpenAI chat-completions endpoint on loopback that misbehaves on demand: each request
    takes the next mode from ``script`` (then ``ok``), one of ok (the mission as the goal),
    garbage, illegal (valid JSON, a goal outside the 48), 429, 500, slow (longer than the
    client's timeout), absent (one of the 48 naming ``absent_goal``), article (the mission with
    "a" for "the"), trickle (a valid answer, one byte per ``trickle_seconds``, until ``stop``),
    hang (reads the request, never answers until ``stop``), reset (closes the connection with a
    TCP reset instead of answering)."""

    def __init__(self):
        self.script, self.requests, self.headers, self.slow_seconds = [], [], [], 1.5
        self.absent_goal, self.trickle_seconds, self.stop = "go to the red ball", 0.5, threading.Event()
        outer = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.requests.append(body)
                outer.headers.append(self.headers)  # case-insensitive .get
                mode = outer.script.pop(0) if outer.script else "ok"
                if mode in ("429", "500"):
                    self.send_response(int(mode))
                    if mode == "429":
                        self.send_header("Retry-After", "0.2")
                    self.send_header("Content-Type", "application/json")
                    self.end_headers()
                    self.wfile.write(b'{"error": {"message": "no", "type": "x"}}')
                    return
                if mode == "slow":
                    time.sleep(outer.slow_seconds)
                if mode == "hang":
                    outer.stop.wait()
                    return
                if mode == "reset":  # SO_LINGER 0: close() sends RST, the client sees a reset connection
                    self.connection.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                    self.connection.close()
                    self.close_connection = True
                    return
                user = body["messages"][-1]["content"]
                mission = user.rsplit("Your mission is: ", 1)[1].split("\n")[0].rstrip(".")
                content = {"ok": json.dumps({"goal": mission}), "garbage": "I think you should go left!",
                           "illegal": json.dumps({"goal": "fly to the moon", "skill": 0}),
                           "absent": json.dumps({"goal": outer.absent_goal}),
                           "article": json.dumps({"goal": mission.replace(" the ", " a ")})}.get(mode, mission)
                data = json.dumps({
                    "id": "x", "object": "chat.completion", "created": 0, "model": body["model"],
                    "choices": [{"index": 0, "finish_reason": "stop",
                                 "message": {"role": "assistant", "content": content}}],
                    "usage": {"prompt_tokens": 7, "completion_tokens": 3, "total_tokens": 10}}).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                    if mode != "trickle":
                        self.wfile.write(data)
                        return
                    for byte in data:  # every read succeeds, so a per-read timeout never fires
                        if outer.stop.wait(outer.trickle_seconds):
                            return
                        self.wfile.write(bytes([byte]))
                        self.wfile.flush()

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def kill(self):
        self.stop.set()
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def fault_server():
    server = FaultServer()
    yield server
    with contextlib.suppress(Exception):
        server.kill()


def test_backend_maps_each_fault(fault_server):
    backend = OpenAIBackend(fault_server.url, "m", structured="none", timeout=0.5)
    system, user = prompt.messages(level_states("BabyAI-GoToObj-v0", [0])[0])
    fault_server.script = ["429", "500", "slow", "garbage"]
    with pytest.raises(RateLimited) as rate:
        backend.complete(system, user)
    assert rate.value.retry_after == pytest.approx(0.2)
    with pytest.raises(BackendError, match="HTTP 500"):
        backend.complete(system, user)
    with pytest.raises(BackendTimeout):
        backend.complete(system, user)
    assert backend.complete(system, user).text == "I think you should go left!"
    done = backend.complete(system, user)
    assert answers.parse_answer(done.text) is not None and done.prompt_tokens == 7
    fault_server.kill()
    with pytest.raises(BackendError):
        backend.complete(system, user)


def test_api_key_comes_from_the_environment_and_is_not_shown(fault_server, monkeypatch):
    monkeypatch.setenv("JAXHRL_TEST_KEY", "sk-secret-123")
    backend = OpenAIBackend(fault_server.url, "m", api_key_env="JAXHRL_TEST_KEY")
    backend.complete(*prompt.messages(level_states("BabyAI-GoToObj-v0", [0])[0]))
    assert fault_server.headers[-1].get("Authorization") == "Bearer sk-secret-123"
    assert "sk-secret" not in backend.name and "sk-secret" not in repr(backend)


def test_consumer_keeps_running_through_every_fault(fault_server, tmp_path):
    # One worker, so requests reach the server in observe order: state 0 gets a 500 then ok;
    # 1: 429 (Retry-After) then ok; 2: garbage; 3: an illegal goal; 4: times out on both
    # attempts; then the server dies mid-run.
    config = LLMConfig(compact=True, workers=1, timeout=0.5, retries=1, backoff=0.05,
                         breaker_failures=4, breaker_cooldown=0.5)
    teacher = make_llm_teacher(str(tmp_path), "openai", config, base_url=fault_server.url, model="m",
                               structured="json_schema")
    envs = level_states("BabyAI-GoToObj-v0", range(40))
    fault_server.script = ["500", "ok", "429", "ok", "garbage", "illegal", "slow", "slow"]
    seconds = []  # of each observe + lookup

    def step(env):
        start = time.perf_counter()
        key = teacher.observe(env)
        teacher.lookup(np.array([key]))
        seconds.append(time.perf_counter() - start)
        return key

    keys = [step(env) for env in envs[:5]]
    assert teacher.drain(timeout=20)
    stats = stats_of(teacher)
    assert (stats["errors"], stats["rate_limited"], stats["invalid"], stats["timeouts"]) == (1, 1, 2, 2)
    assert stats["labels"] == 2 and stats["failed"] == 1
    labels, has = teacher.lookup(np.array(keys))
    assert list(has) == [True, True, False, False, False]
    assert [grammar.CHOICES[i].text for i in labels[:2]] == [envs[0].mission, envs[1].mission]
    assert fault_server.requests[0]["response_format"]["type"] == "json_schema"

    fault_server.kill()
    for env in envs[5:]:  # the consumer goes on stepping; nothing it calls waits
        keys.append(step(env))
    teacher.drain(timeout=20)
    stats = stats_of(teacher)
    assert stats["errors"] >= 2 and stats["breaker_trips"] >= 1 and stats["dropped_breaker"] >= 1
    # A consumer that waited would wait at least 0.5 s on each of the slow states' two tries;
    # one stall of the whole process (a busy machine) is not a wait.
    assert np.median(seconds) < 0.01 and sum(s > 0.25 for s in seconds) <= 1, sorted(seconds)[-3:]
    teacher.close()


def test_a_trickling_server_times_out_on_the_whole_request(fault_server, tmp_path):
    # One byte every 0.2 s: a client timeout that restarts with each byte would wait ~40 s.
    fault_server.trickle_seconds = 0.2
    config = LLMConfig(workers=1, timeout=1.0, retries=0, breaker_failures=100)
    teacher = make_llm_teacher(str(tmp_path), "openai", config, base_url=fault_server.url, model="m",
                               structured="none")
    envs = level_states("BabyAI-GoToObj-v0", [0, 1, 2])
    fault_server.script = ["trickle"]
    start = time.monotonic()
    assert teacher.ask(envs[0], timeout=10) is None
    assert time.monotonic() - start < 3.0
    stats = stats_of(teacher)
    assert stats["stuck"] == 1 and stats["timeouts"] == 1
    key = teacher.observe(envs[1])  # the worker was not held: the next state is labelled
    assert teacher.drain(timeout=10) and teacher.lookup(np.array([key]))[1][0]
    fault_server.script = ["trickle"]
    teacher.observe(envs[2])
    time.sleep(0.3)  # that request is in flight
    start = time.monotonic()
    teacher.close()
    assert time.monotonic() - start < 3.0  # a stuck request does not hold up exit


def test_a_hanging_server_and_a_reset_connection_are_counted_and_never_hold_exit(fault_server, tmp_path):
    config = LLMConfig(workers=1, timeout=1.0, retries=0, breaker_failures=100)
    teacher = make_llm_teacher(str(tmp_path), "openai", config, base_url=fault_server.url, model="m",
                               structured="none")
    envs = level_states("BabyAI-GoToObj-v0", [0, 1, 2, 3])
    fault_server.script = ["hang", "reset"]
    start = time.monotonic()
    assert teacher.ask(envs[0], timeout=10) is None  # hang: cut by the request's deadline
    assert teacher.ask(envs[1], timeout=10) is None  # reset: an error, at once
    assert time.monotonic() - start < 4.0
    stats = stats_of(teacher)
    assert stats["timeouts"] == 1 and stats["errors"] == 1 and stats["labels"] == 0
    assert teacher.ask(envs[2], timeout=10) is not None  # the worker goes on with the next state
    fault_server.script = ["hang"]
    teacher.observe(envs[3])
    time.sleep(0.3)  # that request is in flight, and the server will never answer it
    start = time.monotonic()
    teacher.close()
    assert time.monotonic() - start < 3.0


def test_an_answer_naming_an_absent_object_is_invalid_and_a_is_the(fault_server, tmp_path):
    env = level_states("BabyAI-GoToObj-v0", [0])[0]
    absent = [c for c in range(grammar.NUM_CHOICES) if c not in areas.present_choices(env)]
    fault_server.absent_goal = grammar.CHOICES[absent[0]].text
    teacher = make_llm_teacher(str(tmp_path), "openai", LLMConfig(retries=0), base_url=fault_server.url, model="m",
                               structured="none")
    fault_server.script = ["absent"]
    assert teacher.ask(env, timeout=10) is None
    stats = stats_of(teacher)
    assert stats["invalid"] == 1 and stats["absent"] == 1 and stats["labels"] == 0
    other = level_states("BabyAI-GoToObj-v0", [1])[0]
    assert " the " in other.mission or " a " in other.mission
    fault_server.script = ["article"]
    assert teacher.ask(other, timeout=10) == grammar.parse(other.mission.replace(" a ", " the "))
    assert stats_of(teacher)["labels"] == 1
    teacher.close()


def test_a_second_run_reuses_labels_whatever_the_server_address(fault_server, tmp_path):
    env = level_states("BabyAI-GoToObj-v0", [0])[0]
    first = make_llm_teacher(str(tmp_path), "openai", base_url=fault_server.url, model="m")
    choice = first.ask(env, timeout=10)
    first.close()
    other = FaultServer()  # the same model served elsewhere
    second = make_llm_teacher(str(tmp_path), "openai", base_url=other.url, model="m")
    assert second.ask(env, timeout=10) == choice and other.requests == []
    second.close()
    other.kill()
    with pytest.raises(ValueError, match="another teacher"):
        make_llm_teacher(str(tmp_path), "openai", base_url=other.url, model="another-model")


# ------------------------------------------------------------------ real llama.cpp


@pytest.fixture(scope="module")
def llama_server():
    try:
        with local_llama_server() as url:
            yield url
    except RuntimeError as err:
        pytest.fail(str(err))


@pytest.mark.slow
@pytest.mark.parametrize("structured", ["json_object_schema", "grammar"])
def test_real_server_labels_real_states(llama_server, tmp_path, structured):
    config = LLMConfig(compact=True, timeout=60, retries=0)
    teacher = make_llm_teacher(str(tmp_path), "openai", config, base_url=llama_server, model="planner",
                               structured=structured, max_tokens=32)
    envs = level_states("BabyAI-GoToObj-v0", [0, 1])
    if structured == "grammar":
        envs += level_states("BabyAI-GoToImpUnlock-v0", [2**31])
    keys = np.array([teacher.observe(env) for env in envs])
    assert teacher.drain(timeout=120)
    labels, has = teacher.lookup(keys)
    stats = stats_of(teacher)
    assert has.all(), stats  # the constraint makes every answer one of the 48
    assert stats["labels"] == len(envs) and stats["errors"] == stats["invalid"] == 0
    assert stats["prompt_tokens"] > 100
    teacher.close()


@pytest.mark.slow
def test_real_server_unsupported_dialect_and_free_text_are_counted(llama_server, tmp_path):
    env = level_states("BabyAI-GoToObj-v0", [0])[0]
    teacher = make_llm_teacher(str(tmp_path / "a"), "openai", LLMConfig(timeout=60, retries=0),
                               base_url=llama_server, model="planner", structured="json_schema")
    # llama-cpp-python's server rejects OpenAI's json_schema shape.
    assert teacher.ask(env, timeout=60) is None and stats_of(teacher)["errors"] == 1
    teacher.close()
    teacher = make_llm_teacher(str(tmp_path / "b"), "openai", LLMConfig(timeout=60, retries=0),
                               base_url=llama_server, model="planner", structured="none", max_tokens=24)
    choice = teacher.ask(env, timeout=60)  # unconstrained: valid or counted invalid, never a crash
    stats = stats_of(teacher)
    assert stats["labels"] + stats["invalid"] == 1 and (choice is None) == (stats["invalid"] == 1)
    teacher.close()


@pytest.mark.slow
def test_embedded_model_labels_a_real_state(tmp_path):
    env = level_states("BabyAI-GoToImpUnlock-v0", [2**31 + 1])[0]
    teacher = make_llm_teacher(str(tmp_path), "embedded", LLMConfig(compact=True, timeout=120),
                               max_tokens=32)
    choice = teacher.ask(env, timeout=120)
    assert choice is not None and 0 <= choice < grammar.NUM_CHOICES
    stats = stats_of(teacher)
    assert stats["labels"] == 1 and stats["prompt_tokens"] > 200
    key = teacher.observe(env)  # the label is cached under the observe key too
    assert teacher.lookup(np.array([key]))[0][0] == choice
    teacher.close()
    assert os.path.exists(tmp_path / "llm_labels.sqlite")


# ------------------------------------------------------------------ human planner, benchmark CLI


def test_human_backend_re_asks_until_a_valid_goal(tmp_path):
    import io

    from jaxhrl.teachers.backends import HumanBackend

    out = io.StringIO()
    env = level_states("BabyAI-GoToObj-v0", [0])[0]
    goal = env.mission.replace("go to", "pick up").upper()  # an object on the grid
    backend = HumanBackend(render_dir=str(tmp_path / "pictures"),
                           stdin=io.StringIO(f"fly away\n99\n{goal}!\n"), stdout=out)
    teacher = LLMTeacher(backend, str(tmp_path / "labels.sqlite"),
                         LLMConfig(state="rooms", compact=False, retries=0))
    assert teacher.ask(env) == grammar.parse(goal)
    assert out.getvalue().count("not one of the 48 goals") == 2 and prompt.state_text(env) in out.getvalue()
    assert (tmp_path / "pictures" / "state-00000.png").stat().st_size > 100
    assert HumanBackend.read_goal("17") == 17 and HumanBackend.read_goal('{"goal": "open the red door"}') == 18
    with pytest.raises(EndOfInput):  # end of input stops the planner, not counted as a failed label
        teacher.ask(level_states("BabyAI-GoToObj-v0", [1])[0])
    assert stats_of(teacher)["errors"] == 0
    teacher.close()


def test_human_backend_says_why_a_goal_naming_nothing_on_the_grid_is_refused(tmp_path):
    import io

    from jaxhrl.teachers.backends import HumanBackend

    env = level_states("BabyAI-GoToObj-v0", [0])[0]
    present = areas.present_choices(env)
    absent = next(i for i in range(grammar.NUM_CHOICES) if i not in present and grammar.CHOICES[i].skill == "goto")
    goal = grammar.parse(env.mission.replace(" a ", " the "))
    out = io.StringIO()
    backend = HumanBackend(stdin=io.StringIO(f"{grammar.CHOICES[absent].text}\n{goal}\n"), stdout=out)
    teacher = LLMTeacher(backend, str(tmp_path / "labels.sqlite"), LLMConfig(state="rooms", retries=0))
    assert teacher.ask(env) == goal
    c = grammar.CHOICES[absent]
    assert f"there is no {c.color} {c.type} on the grid" in out.getvalue()
    assert out.getvalue().count(prompt.state_text(env, False)) <= 1 and out.getvalue().count("Goal (") == 2
    assert stats_of(teacher)["absent"] == 0  # refused before it became a label
    teacher.close()


@pytest.mark.parametrize("argv, message", [
    (["--backends", "gpt9"], "unknown backend gpt9"),
    (["--backends", "openai"], "needs --base-url and --model"),
    (["--states", "0"], "must be positive"),
])
def test_teacher_benchmark_bad_input(argv, message):
    run = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "teacher.py"), *argv],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and message in run.stderr and len(run.stderr.strip().splitlines()) == 1
