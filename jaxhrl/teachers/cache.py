"""`LLMTeacher`: the `teachers.base.Teacher` that asks an LLM backend, behind an asynchronous,
persistent label cache.

* Key: `prompt.key_of(state text, mission)`, so states the LLM cannot tell apart share a label.
* Persistence (`store`): a kill loses at most the labels in flight, and a restart or a second run
  never pays for a state twice. Invalid answers are stored too (choice -1, "no label"): asking
  again would cost as much and, at temperature 0, answer the same.
* Never blocking the training loop: `observe` renders the text (well under a millisecond),
  enqueues with ``put_nowait`` into a bounded queue (full: dropped and counted) and returns;
  `lookup` reads an in-memory dict. Background threads do the requests.
* Failures: a request timeout, bounded retries with exponential backoff that honours HTTP 429
  ``Retry-After``, and a circuit breaker (after ``breaker_failures`` consecutive failed
  requests nothing is sent for ``breaker_cooldown`` seconds; work arriving meanwhile is dropped
  and counted). A transport failure is not stored: the state may be asked again later.
Built by `factory.make_llm_teacher`; settings and breaker in `llm_config`.
"""

from __future__ import annotations

import collections
import contextlib
import hashlib
import queue
import threading
import time

import numpy as np

from jaxhrl.teachers import answers, areas, prompt
from jaxhrl.teachers.transport import BackendTimeout, RateLimited
from jaxhrl.teachers.base import lookup_in
from jaxhrl.teachers.llm_config import Breaker, LLMConfig  # noqa: F401 (LLMConfig: where runs' configs find it)
from jaxhrl.teachers.store import ForeignLabels, LabelStore  # noqa: F401 (ForeignLabels: re-exported)

DB_NAME = "llm_labels.sqlite"


class _Job:
    __slots__ = ("key", "state", "mission", "system", "user", "present", "candidates")

    def __init__(self, key, state, mission, system, user, present=None, candidates=None):
        self.key, self.state, self.mission, self.system, self.user = key, state, mission, system, user
        self.present, self.candidates = present, candidates  # choice lists; None: not checked


_COUNTERS = ("hits", "misses", "queued", "dropped", "dropped_breaker", "requests", "errors", "timeouts",
             "rate_limited", "invalid", "absent", "stuck", "labels", "failed", "cancelled")


class LLMTeacher:
    """`teachers.base.Teacher` over an LLM backend (see the module docstring)."""

    def __init__(self, backend, label_path: str, config: LLMConfig = LLMConfig()):
        self.backend, self.config = backend, config
        self.name = f"llm({backend.name})"
        by_areas = config.state == "areas"
        self._system = areas.areas_system_prompt() if by_areas else prompt.system_prompt(config.compact)
        self._scores = getattr(backend, "scores_choices", False)
        prompt_id = hashlib.sha256(self._system.encode()).hexdigest()[:12]
        identity = getattr(backend, "identity", backend.name)
        view = "areas" if by_areas else f"compact={config.compact}"
        if self._scores:
            view += f"|candidates={config.candidates}"
        self.store = LabelStore(label_path, f"{identity}|{view}|prompt={prompt_id}")
        self._labels = self.store.load()  # key -> choice (-1: answered, but not a valid choice)
        self.reused = len(self._labels)
        self._pending: set[int] = set()
        self._lock = threading.Lock()  # guards _labels, _pending, counters, breaker, latencies
        self._idle = threading.Condition(self._lock)
        self._breaker = Breaker(config.breaker_failures, config.breaker_cooldown)
        self._count = dict.fromkeys(_COUNTERS, 0)
        self._latency = collections.deque(maxlen=2048)  # seconds of successful requests
        self._tokens = collections.deque(maxlen=2048)
        self._started = time.monotonic()
        self._queue: queue.Queue = queue.Queue(maxsize=config.queue_size)
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._work, name=f"llm-teacher-{i}", daemon=True)
                         for i in range(config.workers)]
        for t in self._threads:
            t.start()

    # ------------------------------------------------------------- Teacher

    def _state(self, env) -> str:
        if self.config.state == "areas":
            return areas.areas_text(env)
        return prompt.state_text(env, self.config.compact)

    def _job(self, env, key, state) -> _Job:
        candidates = areas.candidate_choices(env, self.config.candidates) if self._scores else None
        user = (areas.areas_user_prompt if self.config.state == "areas" else prompt.user_prompt)(state, env.mission)
        return _Job(key, state, env.mission, self._system, user, areas.present_choices(env), candidates)

    def observe(self, env, query: bool = True) -> int:
        env = env.unwrapped
        state, mission = self._state(env), env.mission
        key = prompt.key_of(state, mission)
        with self._lock:
            if key in self._labels:
                self._count["hits"] += 1
                return key
            self._count["misses"] += 1
            if not query or key in self._pending:
                return key
            if self._breaker.is_open():
                self._count["dropped_breaker"] += 1
                return key
            try:
                self._queue.put_nowait(self._job(env, key, state))
            except queue.Full:
                self._count["dropped"] += 1
                return key
            self._pending.add(key)
            self._count["queued"] += 1
        return key

    def lookup(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            return lookup_in(self._labels, np.asarray(keys))

    def ask(self, env, timeout: float | None = None) -> int | None:
        """A label for this state now (blocking, in the caller's thread), or None."""
        env = env.unwrapped
        if hasattr(self.backend, "show"):
            self.backend.show(env)  # the human backend saves a picture
        state, mission = self._state(env), env.mission
        key = prompt.key_of(state, mission)
        with self._lock:
            if key in self._labels:
                self._count["hits"] += 1
                choice = self._labels[key]
                return choice if choice >= 0 else None
            self._count["misses"] += 1
        deadline = None if timeout is None else time.monotonic() + timeout
        choice = self._label(self._job(env, key, state), deadline)
        return choice if choice is not None and choice >= 0 else None

    def stats(self) -> dict[str, float]:
        with self._lock:
            out = {k: float(v) for k, v in self._count.items()}
            latency = np.array(self._latency) if self._latency else np.full(1, np.nan)
            out.update(
                pending=float(len(self._pending)), stored=float(len(self._labels)), reused=float(self.reused),
                hit_rate=out["hits"] / max(1.0, out["hits"] + out["misses"]),
                latency_p50=float(np.percentile(latency, 50)), latency_p95=float(np.percentile(latency, 95)),
                prompt_tokens=float(np.mean(self._tokens)) if self._tokens else float("nan"),
                labels_per_s=out["labels"] / max(1e-9, time.monotonic() - self._started),
                breaker_open=float(self._breaker.is_open()), breaker_trips=float(self._breaker.trips))
        return {f"teacher/{k}": v for k, v in out.items()}  # the log namespace BotTeacher uses too

    def wait(self, key: int, timeout: float | None = None) -> bool:
        """Block until ``key`` is no longer pending (labelled, invalid or failed); True if so.
        The training loop's bounded-lag mode uses it; by default nothing waits."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._idle:
            while key in self._pending:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._idle.wait(left)
        return True

    def drain(self, timeout: float | None = None) -> bool:
        """Wait until nothing is queued or in flight (tests, benchmarks, shutdown); True if so."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._idle:
            while self._pending:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._idle.wait(left)
        return True

    def cancel_queued(self) -> int:
        """Drop the queries not yet sent (a request in flight still finishes); returns how many.
        The training loop calls it once labels no longer change its updates."""
        with self._idle:
            cancelled = 0
            while True:
                try:
                    job = self._queue.get_nowait()
                except queue.Empty:
                    break
                self._pending.discard(job.key)
                cancelled += 1
            self._count["cancelled"] += cancelled
            self._idle.notify_all()
        return cancelled

    def close(self) -> None:
        self._stop.set()  # workers abandon a request in flight (its daemon thread dies with the process)
        for t in self._threads:
            t.join(timeout=2.0)
        self.store.close()
        with contextlib.suppress(Exception):  # a backend still serving an abandoned request
            self.backend.close()

    # ------------------------------------------------------------- workers

    def _work(self) -> None:
        while not self._stop.is_set():
            try:
                job = self._queue.get(timeout=0.1)
            except queue.Empty:
                continue
            try:
                self._label(job, None)
            except Exception:  # noqa: BLE001  e.g. the label file's disk is full: count, keep serving
                with self._lock:
                    self._count["errors"] += 1
            finally:
                with self._idle:
                    self._pending.discard(job.key)
                    self._idle.notify_all()

    def _label(self, job: _Job, deadline: float | None) -> int | None:
        """Request with retries; store and return the choice (-1: invalid answer), None on failure."""
        cfg = self.config
        for attempt in range(cfg.retries + 1):
            timeout = cfg.timeout if deadline is None else min(cfg.timeout, deadline - time.monotonic())
            if timeout <= 0:
                break
            with self._lock:
                if self._breaker.is_open():
                    self._count["dropped_breaker"] += 1
                    return None
                self._count["requests"] += 1
            delay = cfg.backoff * 2 ** attempt
            try:
                done = self._request(job, timeout)
            except RateLimited as e:
                failure, delay = "rate_limited", e.retry_after if e.retry_after is not None else delay
            except BackendTimeout:
                failure = "timeouts"
            except Exception:  # noqa: BLE001  a backend bug must not kill the worker
                failure = "errors"
            else:
                return self._store(job, done)
            with self._lock:
                self._count[failure] += 1
                self._breaker.record(False)
            delay = min(delay, cfg.max_delay)
            if attempt == cfg.retries or (deadline is not None and time.monotonic() + delay >= deadline):
                break
            if self._stop.wait(delay):  # close() cuts the wait short
                break
        with self._lock:
            self._count["failed"] += 1
        return None

    def _request(self, job: _Job, timeout: float):
        """``backend.complete`` in its own daemon thread under a deadline for the whole request.
        A client's own timeout restarts with every byte received, so a server that trickles its
        answer would hold a worker forever; past the deadline (or at close) the request is
        abandoned, counted as stuck, and this worker goes on with a fresh thread next time."""
        box: dict = {}
        finished = threading.Event()
        options = {"choices": job.candidates} if self._scores else {}
        if getattr(self.backend, "unbounded", False):  # a person answers: no deadline
            return self.backend.complete(job.system, job.user, timeout=timeout, **options)

        def call():
            try:
                box["done"] = self.backend.complete(job.system, job.user, timeout=timeout, **options)
            except BaseException as e:  # noqa: BLE001  handed to the waiting worker
                box["error"] = e
            finally:
                finished.set()

        threading.Thread(target=call, name="llm-request", daemon=True).start()
        deadline = time.monotonic() + timeout
        while not finished.wait(min(0.1, max(0.0, deadline - time.monotonic()))):
            if self._stop.is_set() or time.monotonic() >= deadline:
                with self._lock:
                    self._count["stuck"] += 1
                raise BackendTimeout(f"no whole answer within {timeout:.1f} s")
        if "error" in box:
            raise box["error"]
        return box["done"]

    def _store(self, job: _Job, done) -> int:
        choice = answers.parse_answer(done.text)
        if choice is not None and job.present is not None and choice not in job.present:
            # One of the 48 but naming nothing on the grid: no skill can achieve it.
            with self._lock:
                self._count["absent"] += 1
            choice = None
        label = -1 if choice is None else choice
        self.store.put(job.key, label, done.text, job.state, job.mission, done.seconds)
        with self._lock:
            self._breaker.record(True)
            self._labels[job.key] = label
            self._latency.append(done.seconds)
            if done.prompt_tokens > 0:
                self._tokens.append(done.prompt_tokens)
            self._count["labels" if choice is not None else "invalid"] += 1
        return label
