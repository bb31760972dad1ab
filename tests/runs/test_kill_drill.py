"""Kill drill: tiny planner and skill runs killed with SIGKILL while they write a log interval
(replay, checkpoint, metrics line) and at random times, then resumed to the end.

After the drill every interval is in metrics.jsonl exactly once, in order; each kept checkpoint
has its replay file, holding exactly the options that checkpoint counted; and a finished run
given --resume again trains nothing.
"""

import json
import os
import random
import subprocess
import sys
import time

import numpy as np
import pytest
from support import CACHE, ROOT, last_line
from support import TINY as SKILL_TINY

INTERVAL = 256
PLANNER_TINY = [
    "--env", "BabyAI-GoToObj-v0", "--num-envs", "4", "--log-interval", str(INTERVAL), "--eval-episodes", "1",
    "--no-progress", "--teacher", "none", "--dqn.warmup", "4", "--dqn.batch-size", "8", "--net.embed", "8",
    "--net.cell", "8", "--net.hidden", "32", "--net.goal", "16", "--net.word-embed", "8",
]
ENV = {**os.environ, "JAX_PLATFORMS": "cpu", **CACHE}


def start(script, args, run_dir):
    return subprocess.Popen([sys.executable, str(ROOT / "train" / script), *args, "--run-dir", str(run_dir),
                             "--resume"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=ENV)


def metrics_lines(run_dir) -> int:
    try:
        return (run_dir / "metrics.jsonl").read_text().count("\n")
    except FileNotFoundError:
        return 0


def writing_replay(run_dir) -> bool:
    return any(p.name.endswith(".tmp.npz") for p in _listdir(run_dir / "replay"))


def writing_checkpoint(run_dir) -> bool:
    return any("tmp" in p.name for p in _listdir(run_dir / "checkpoints"))


def committed_not_logged(run_dir) -> bool:
    """A checkpoint newer than the last metrics line: the kill lands between the two."""
    steps = [int(p.name) for p in _listdir(run_dir / "checkpoints") if p.name.isdigit()]
    return bool(steps) and max(steps) > INTERVAL * metrics_lines(run_dir)


def _listdir(path):
    try:
        return list(path.iterdir())
    except FileNotFoundError:
        return []


def anew(predicate):
    """A kill point: ``predicate`` turning true after the resumed run has made it false (what a
    killed run left behind does not count)."""
    seen_false = []

    def trigger(run_dir):
        if not predicate(run_dir):
            seen_false.append(True)
            return False
        return bool(seen_false)

    return trigger


def at_random(seconds):
    """A kill point ``seconds`` after the run's first new metrics line (past start-up: a kill in
    the middle of training)."""
    initial, deadline = [], []

    def trigger(run_dir):
        lines = metrics_lines(run_dir)
        if not initial:
            initial.append(lines)
        if not deadline and lines > initial[0]:
            deadline.append(time.monotonic() + seconds)
        return bool(deadline) and time.monotonic() >= deadline[0]

    return trigger


def kill_when(script, args, run_dir, trigger, timeout=120) -> bool:
    """Run until ``trigger(run_dir)`` holds, then SIGKILL; False if the run ended first."""
    proc = start(script, args, run_dir)
    deadline = time.monotonic() + timeout
    try:
        while proc.poll() is None:
            if trigger(run_dir):
                proc.kill()
                proc.wait()
                return True
            assert time.monotonic() < deadline, "the run neither ended nor met its kill point"
            time.sleep(0.0005)
        assert proc.returncode == 0, proc.stderr.read().decode()[-3000:]
        return False
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        proc.stderr.close()


def finish(script, args, run_dir):
    proc = start(script, args, run_dir)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err.decode()[-3000:]


def check_run(run_dir, frames):
    lines = [json.loads(ln) for ln in (run_dir / "metrics.jsonl").read_text().splitlines()]
    # every interval once, in order: nothing lost, nothing repeated
    assert [ln["frames"] for ln in lines] == list(range(INTERVAL, frames + 1, INTERVAL))
    return lines


def check_finished_run_is_not_trained_again(script, args, run_dir):
    before = (run_dir / "metrics.jsonl").read_text()
    steps = sorted(p.name for p in (run_dir / "checkpoints").iterdir())
    proc = subprocess.run([sys.executable, str(ROOT / "train" / script), *args, "--run-dir", str(run_dir),
                           "--resume"], capture_output=True, text=True, env=ENV, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert last_line(proc.stdout) == json.loads(before.splitlines()[-1])
    assert [json.loads(ln) for ln in (run_dir / "metrics.jsonl").read_text().splitlines()] == \
        [json.loads(ln) for ln in before.splitlines()]
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == steps


@pytest.mark.slow
def test_planner_run_survives_kills_during_replay_checkpoint_and_metrics_writes(tmp_path):
    frames = 7 * INTERVAL
    args = [*PLANNER_TINY, "--frames", str(frames)]
    run_dir = tmp_path / "planner"
    rng = random.Random(0)
    kills = 0
    for trigger in (anew(writing_replay), anew(writing_checkpoint), anew(committed_not_logged),
                    at_random(rng.uniform(0, 1.0))):
        kills += kill_when("planner.py", args, run_dir, trigger)
    assert kills >= 3  # the drill killed the run, not only watched it finish
    finish("planner.py", args, run_dir)
    lines = check_run(run_dir, frames)
    assert all(ln["planner/replay_size"] == ln["planner/options"] for ln in lines)  # n-step 1: one per option
    for step in sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir()):
        line = next(ln for ln in lines if ln["frames"] == step)
        with np.load(run_dir / "replay" / f"{step}.npz") as replay:  # the replay of that very checkpoint
            assert len(replay["action"]) == line["planner/options"]
    assert sorted(p.name for p in (run_dir / "replay").iterdir()) == \
        sorted(f"{p.name}.npz" for p in (run_dir / "checkpoints").iterdir())  # no stray or temporary files
    check_finished_run_is_not_trained_again("planner.py", args, run_dir)


@pytest.mark.slow
def test_skill_run_survives_kills_during_checkpoint_and_metrics_writes(tmp_path):
    frames = 6 * INTERVAL
    args = [*SKILL_TINY, "--frames", str(frames)]
    run_dir = tmp_path / "skill"
    rng = random.Random(1)
    kills = 0
    for trigger in (anew(writing_checkpoint), anew(committed_not_logged), at_random(rng.uniform(0, 1.0))):
        kills += kill_when("skills.py", args, run_dir, trigger)
    assert kills >= 2
    finish("skills.py", args, run_dir)
    lines = check_run(run_dir, frames)
    assert [ln["updates"] for ln in lines] == list(range(2, 2 * len(lines) + 1, 2))  # 128 frames per update
    check_finished_run_is_not_trained_again("skills.py", args, run_dir)
