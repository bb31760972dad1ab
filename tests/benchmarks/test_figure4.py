"""benchmarks/figure4.py: its grid through a real local Ray head, resumption, bad input, the
archive that outlives the run folders, and the statistics over seeds."""

import contextlib
import importlib.metadata
import json
import os
import pathlib
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest
from support import CACHE, ROOT

SCRIPT = str(ROOT / "benchmarks" / "figure4.py")
# A subset of the --quick grid that keeps the test short: one flat baseline and one planner
# (the evaluation-only bot), on one level. The other methods go through the same code path.
SUBSET = ["--quick", "--methods", "flat-a2c", "bot", "--levels", "BabyAI-GoToObjMazeOpen-v0"]
ENV = {**os.environ, "JAX_PLATFORMS": "cpu", **CACHE}


def files(folder: pathlib.Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def ray_head():
    """A Ray head on 127.0.0.1 (``ray start --block`` in its own process group, killed afterwards)."""
    pytest.importorskip("ray")
    port = _free_port()
    temp_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit 107 chars
    # Ray 2.61 turns token authentication on by default: the head and the driver share a token file.
    token = pathlib.Path(temp_dir) / "auth_token"
    token.write_text(secrets.token_hex(32))
    ENV["RAY_AUTH_TOKEN_PATH"] = str(token)
    head = subprocess.Popen(
        [str(ROOT / ".venv" / "bin" / "ray"), "start", "--head", "--block", "--node-ip-address", "127.0.0.1",
         "--port", str(port), "--num-cpus", "2", "--include-dashboard=false", "--temp-dir", temp_dir,
         "--disable-usage-stats"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV, start_new_session=True)
    try:
        deadline = time.time() + 90
        while time.time() < deadline:  # the GCS listens on the port once the head is up
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert head.poll() is None, "ray start exited"
            time.sleep(0.5)
        yield f"127.0.0.1:{port}"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(5)  # SIGTERM makes ray start drain for ~30 s against a GCS already gone
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(head.pid, signal.SIGKILL)
            head.wait()
        ENV.pop("RAY_AUTH_TOKEN_PATH", None)
        shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.mark.slow
def test_quick_grid_through_a_local_ray_head_then_resumes_locally(ray_head, tmp_path):
    archive = tmp_path / "archive"
    out = subprocess.run([sys.executable, SCRIPT, *SUBSET, "--run-root", str(tmp_path), "--ray", ray_head,
                          "--archive", str(archive)], capture_output=True, text=True, env=ENV, timeout=400)
    assert out.returncode == 0, out.stderr[-3000:]
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    level = figures["BabyAI-GoToObjMazeOpen-v0"]
    assert set(level) == {"flat-a2c", "bot"}
    assert level["flat-a2c"]["frames"] >= 256 and 0 <= level["flat-a2c"]["success"]["mean"] <= 1
    assert level["bot"]["trained"] is False and level["bot"]["return"]["mean"] is not None
    run = tmp_path / "BabyAI-GoToObjMazeOpen-v0"
    assert (run / "flat-a2c-s1" / "metrics.jsonl").exists()  # gathered back from the task
    assert any((run / "flat-a2c-s1" / "checkpoints").iterdir())
    for name in ("results.json", "figure4.md", "BabyAI-GoToObjMazeOpen-v0.png"):
        assert (tmp_path / name).exists() and (archive / name).exists(), name
    assert files(archive / "BabyAI-GoToObjMazeOpen-v0") == [
        "bot-s1/cpu.json", "bot-s1/provenance.jsonl", "bot-s1/result.json", "flat-a2c-s1/config.json",
        "flat-a2c-s1/cpu.json", "flat-a2c-s1/metrics.jsonl", "flat-a2c-s1/provenance.jsonl"]
    assert level["flat-a2c"]["cpu_hours"] > 0 and level["flat-a2c"]["cpu_unrecorded_runs"] == 0

    # A second call (no Ray) finds every run finished and only rebuilds the outputs.
    before = (run / "flat-a2c-s1" / "metrics.jsonl").read_text()
    again = subprocess.run([sys.executable, SCRIPT, *SUBSET, "--run-root", str(tmp_path)],
                           capture_output=True, text=True, env=ENV, timeout=120)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "2 of 2 done before" in again.stderr
    assert (run / "flat-a2c-s1" / "metrics.jsonl").read_text() == before
    assert json.loads(again.stdout.strip().splitlines()[-1]) == figures


@pytest.mark.parametrize("args,needle", [
    (["--methods", "flat-sac"], "flat-sac"),
    (["--summary-methods", "dqn", "dqm"], "--summary-methods: unknown dqm"),
    (["--levels", "BabyAI-Nope-v0"], "unknown environment"),
    (["--summary-levels", "BabyAI-Nope-v0"], "--summary-levels: unknown environment"),
    (["--frames", "0"], "frames"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, args, needle):
    out = subprocess.run([sys.executable, SCRIPT, *args, "--run-root", str(tmp_path / "x")],
                         capture_output=True, text=True, env=ENV, timeout=60)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1 and needle in out.stderr, out.stderr
    assert not (tmp_path / "x").exists()


def test_finished_and_run_folder_archives(tmp_path):
    """What resumption and Ray transport rest on: a run is finished only at its frame budget (or,
    evaluation-only, with its result.json); a folder survives pack/unpack and replaces the old one."""
    from jaxhrl.runs import cluster
    from jaxhrl.runs import grid as experiments

    run = tmp_path / "run"
    job = experiments.Job(run, "train/flat.py", (), frames=512)
    assert not experiments.finished(job)
    run.mkdir()
    (run / "metrics.jsonl").write_text('{"frames": 256}\n')
    assert not experiments.finished(job)  # killed half-way: runs again (and resumes)
    (run / "metrics.jsonl").write_text('{"frames": 256}\n{"frames": 640}\n')
    assert experiments.finished(job)
    assert not experiments.finished(experiments.Job(run, "train/planner.py", (), frames=None))
    (run / "checkpoints" / "4").mkdir(parents=True)
    (run / "checkpoints" / "4" / "state").write_bytes(b"\0\1\2")
    archive = cluster.pack(run)
    (run / "stale").write_text("replaced by the archive")
    cluster.unpack(archive, run)
    assert sorted(p.relative_to(run).as_posix() for p in run.rglob("*")) == [
        "checkpoints", "checkpoints/4", "checkpoints/4/state", "metrics.jsonl"]
    assert cluster.pack(tmp_path / "none") is None


def test_a_run_records_its_cpu_time_summed_over_invocations(tmp_path):
    from jaxhrl.runs import cputime, provenance
    from jaxhrl.runs import grid as experiments

    run = tmp_path / "run"
    job = experiments.Job(run, "this", (), frames=None)  # `python -m this` ignores --run-dir, prints, exits 0
    experiments.execute(job)
    first = json.loads((run / "cpu.json").read_text())
    assert first["invocations"] == 1 and first["cpu_s"] > 0 and first["wall_s"] > 0
    assert (run / "result.json").exists() and "Zen" in (run / "stdout.log").read_text()
    line = json.loads((run / "provenance.jsonl").read_text())
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=provenance.ROOT, capture_output=True, text=True)
    assert line["commit"] == (head.stdout.strip() if head.returncode == 0 else None)
    assert line["xla_flags"] == os.environ.get("XLA_FLAGS")
    assert line["jax"] == importlib.metadata.version("jax")
    assert line["cpu"] and line["modified"] in (True, False, None)
    cputime.add_cpu_time(run, 2.0, 3.0)  # a resumed run adds its next part
    total = json.loads((run / "cpu.json").read_text())
    assert total["invocations"] == 2 and total["cpu_s"] == pytest.approx(first["cpu_s"] + 2.0, abs=0.1)
    assert cputime.cpu_seconds(run) == total["cpu_s"] and cputime.cpu_seconds(tmp_path) is None


def test_a_killed_invocation_counts_its_cpu_time_up_to_its_last_poll(tmp_path, monkeypatch):
    from jaxhrl.runs import cputime
    from jaxhrl.runs import grid as experiments

    monkeypatch.setattr(cputime, "CPU_POLL_S", 0.2)
    busy = subprocess.Popen([sys.executable, "-c", "import time\nt = time.process_time()\n"
                             "while time.process_time() - t < 1.5: pass"])
    status, usage = cputime.wait_polling_cpu(busy.pid, tmp_path, time.perf_counter())
    polled = json.loads((tmp_path / cputime.CPU_SO_FAR).read_text())
    assert os.waitstatus_to_exitcode(status) == 0 and 0.5 < polled["cpu_s"] <= usage.ru_utime + usage.ru_stime + 0.05
    own = os.times()  # this process, and the children it has waited for (the busy one above)
    expected = own.user + own.system + own.children_user + own.children_system
    assert cputime.process_cpu_seconds(os.getpid()) == pytest.approx(expected, abs=0.5)

    run = tmp_path / "run"  # as a killed invocation leaves it: its seconds so far, no cpu.json
    run.mkdir()
    (run / cputime.CPU_SO_FAR).write_text(json.dumps({"cpu_s": 5.0, "wall_s": 6.0}))
    experiments.execute(experiments.Job(run, "this", (), frames=None))
    total = json.loads((run / "cpu.json").read_text())
    assert total["invocations"] == 2 and total["killed"] == 1 and total["cpu_s"] > 5.0 and total["wall_s"] > 6.0
    assert not (run / cputime.CPU_SO_FAR).exists()


def test_bootstrap_interval_of_the_mean_over_seeds():
    from jaxhrl.benchmarks import statistics

    assert statistics.bootstrap_ci95([0.4]) is None  # one seed: no spread to resample
    assert statistics.seed_statistics([0.4]) == {"mean": 0.4, "ci95": None, "per_seed": [0.4]}
    same = statistics.seed_statistics([0.3, 0.3, 0.3])
    assert same["ci95"][0] == same["ci95"][1] == pytest.approx(0.3)  # identical seeds: zero width
    spread = statistics.seed_statistics([0.1, 0.5, 0.9])
    lo, hi = spread["ci95"]
    assert 0.1 <= lo < spread["mean"] < hi <= 0.9
    assert statistics.seed_statistics([0.1, 0.5, 0.9]) == spread  # a fixed generator: it repeats
    curves = statistics.seed_statistics([[0.0, 0.2, 0.6], [0.0, 0.4, 1.0]])  # seeds x points
    assert curves["mean"] == pytest.approx([0.0, 0.3, 0.8])
    (lo, hi), mean = curves["ci95"], curves["mean"]
    assert lo[0] == hi[0] == 0.0 and all(a <= m <= b for a, m, b in zip(lo, mean, hi))


def test_frames_to_half_success_is_the_first_logged_point_that_reaches_it():
    from jaxhrl.benchmarks import statistics

    frames = [0, 100, 200, 300]
    assert statistics.frames_to_reach(frames, [0.1, 0.49, 0.5, 0.2]) == 200
    assert statistics.frames_to_reach(frames, [0.6, 0.0, 0.0, 0.0]) == 0
    assert statistics.frames_to_reach(frames, [0.1, 0.2, 0.3, 0.4]) is None
    assert statistics.frames_to_reach_ci95([100, 200, 300]) is not None
    assert statistics.frames_to_reach_ci95([100, None, 300]) is None  # a seed's frames unknown: no interval
    assert statistics.frames_to_reach_ci95([100]) is None


def test_every_method_is_a_valid_command_line_of_its_program():
    from jaxhrl.benchmarks.figure4 import methods as figure4
    from jaxhrl.planner.config import FixedPlannerConfig, PlannerTrainConfig
    from jaxhrl.runs import cli
    from jaxhrl.skills.config import FlatTrainConfig

    cfg = figure4.Figure4Config(quick=True, levels=("BabyAI-GoToObj-v0",)).resolved()
    parsed = {}
    for run in figure4.jobs(cfg):
        method = run.run_dir.name.rsplit("-s", 1)[0]
        kind = (FlatTrainConfig if run.program == "jaxhrl.programs.flat" else
                PlannerTrainConfig if figure4.METHODS[method][2] else FixedPlannerConfig)
        parsed[method] = cli.parse(kind, [*run.args, "--run-dir", str(run.run_dir)])
    assert set(parsed) == set(figure4.METHODS)
    assert (parsed["bot-dqn"].teacher, parsed["bot-dqn"].bot_accuracy) == ("bot", 1.0)
    assert (parsed["dial-dqn"].teacher, parsed["dial-dqn"].bot_accuracy) == ("bot", 0.6)


def test_a_summary_lists_the_levels_and_methods_in_one_order_whatever_the_command_ran():
    from jaxhrl.benchmarks.figure4 import methods as figure4

    cfg = figure4.Figure4Config(levels=("BabyAI-GoToObj-v0", figure4.LEVELS[2]), methods=("bot-dqn", "dqn"),
                                seeds=(4,)).resolved()
    whole = figure4.whole_grid(cfg)
    assert whole.levels == (*figure4.LEVELS, "BabyAI-GoToObj-v0") and whole.seeds == (*figure4.SEEDS, 4)
    assert whole.methods == tuple(figure4.METHODS)
    # a grid on one level of its own: its summary does not list the test levels as not finished
    alone = ("BabyAI-GoToObj-v0",)
    one_level = figure4.Figure4Config(levels=alone, summary_levels=alone).resolved()
    assert figure4.whole_grid(one_level).levels == alone


def test_the_archive_is_on_by_default_off_with_quick_and_can_be_turned_off():
    from jaxhrl.benchmarks.figure4 import methods as figure4
    from jaxhrl.runs import cli

    def resolve(*args):
        return cli.parse(figure4.Figure4Config, list(args)).resolved().archive_root

    assert resolve() == pathlib.Path("docs/figure4")
    assert resolve("--quick") is None
    assert resolve("--quick", "--archive", "kept") == pathlib.Path("kept")
    assert resolve("--archive", "") is None


LEVEL = "BabyAI-GoToObj-v0"
# A tiny grid on one level (methods and seeds given by each test), its runs written by fake_run.
GRID = ["--levels", LEVEL, "--frames", "512", "--log-interval", "256", "--jobs", "1"]
SUCCESS = {1: [0.2, 0.6], 2: [0.5, 0.8]}  # per seed, at 256 and 512 frames


def fake_run(calls: list):
    """An `experiments.execute` that writes what a finished run leaves, big files included."""

    def execute(job, run_dir=None):
        calls.append(job.run_dir)
        run_dir = pathlib.Path(run_dir or job.run_dir)
        (run_dir / "checkpoints" / "512").mkdir(parents=True)
        for name in ("checkpoints/512/state", "replay.npz", "tensorboard", "llm_labels.sqlite", "stdout.log"):
            (run_dir / name).write_bytes(b"\0" * 64)
        if job.frames is None:
            (run_dir / "result.json").write_text('{"episodes": 5, "success_rate": 1.0, "return_mean": 0.9}\n')
            return
        seed = int(job.run_dir.name.rsplit("-s", 1)[1])
        (run_dir / "config.json").write_text(json.dumps({"eval_episodes": 4 * seed}) + "\n")
        lines = [{"frames": frames, "eval/success_rate": s, "eval/return_mean": s / 2, "fps": 100.0}
                 for frames, s in zip((256, 512), SUCCESS[seed])]
        (run_dir / "metrics.jsonl").write_text("".join(json.dumps(line) + "\n" for line in lines))

    return execute


def figure4_main(*args) -> dict:
    from jaxhrl.benchmarks import figure4

    return figure4.main([*GRID, *args])


def test_finished_runs_are_archived_and_count_as_finished_without_their_run_folders(tmp_path, monkeypatch,
                                                                                     capsys):
    from jaxhrl.runs import grid as experiments

    calls = []
    monkeypatch.setattr(experiments, "execute", fake_run(calls))
    root, archive = tmp_path / "runs", tmp_path / "archive"
    where = ["--run-root", str(root), "--archive", str(archive)]
    figures = figure4_main("--methods", "flat-a2c", "bot", "--seeds", "1", "2", *where)
    assert len(calls) == 3
    assert files(archive / LEVEL) == ["bot-s1/result.json", "flat-a2c-s1/config.json",
                                      "flat-a2c-s1/metrics.jsonl", "flat-a2c-s2/config.json",
                                      "flat-a2c-s2/metrics.jsonl"]  # no checkpoints, replay, logs, caches
    assert sorted(p.name for p in archive.iterdir()) == [LEVEL, f"{LEVEL}.png", "figure4.md", "results.json"]

    rows = json.loads((archive / "results.json").read_text())
    assert rows == json.loads((root / "results.json").read_text())
    row = next(r for r in rows if r["method"] == "flat-a2c")
    assert {"level", "method", "frames", "seeds", "success", "return", "frames_to_0.5",
            "frames_to_0.5_per_seed", "episodes", "paper_return", "curves"} <= set(row)
    assert (row["level"], row["frames"], row["seeds"], row["paper_return"]) == (LEVEL, 512, [1, 2], None)
    assert row["episodes"] == [4, 8]  # as each run recorded it, not this command's --eval-episodes
    assert row["success"]["mean"] == pytest.approx(0.7) and row["success"]["per_seed"] == [0.6, 0.8]
    lo, hi = row["success"]["ci95"]
    assert 0.6 <= lo <= 0.7 <= hi <= 0.8
    assert row["return"]["per_seed"] == [0.3, 0.4]
    assert (row["frames_to_0.5"], row["frames_to_0.5_per_seed"]) == (512, [512, 256])  # mean 0.35 then 0.7
    lo, hi = row["frames_to_0.5_ci95"]  # of the per-seed frames' mean, 384
    assert 256 <= lo < 384 < hi <= 512
    curves = row["curves"]
    assert curves["frames"] == [256, 512] and curves["success"]["per_seed"] == [SUCCESS[1], SUCCESS[2]]
    assert curves["success"]["mean"] == pytest.approx([0.35, 0.7]) and len(curves["success"]["ci95"]) == 2
    assert curves["return"]["mean"] == pytest.approx([0.175, 0.35])
    bot = next(r for r in rows if r["method"] == "bot")
    assert bot["curves"] is None and bot["success"] == {"mean": 1.0, "ci95": None, "per_seed": [1.0]}
    assert bot["episodes"] == 5
    assert figures[LEVEL]["flat-a2c"]["success"] == row["success"]
    assert "curves" not in figures[LEVEL]["flat-a2c"]
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == figures

    # Another day, another machine: runs/ is gone, the archive was kept. Nothing runs again.
    shutil.rmtree(root)
    assert figure4_main("--methods", "flat-a2c", "bot", "--seeds", "1", "2", *where) == figures
    assert len(calls) == 3 and not (root / LEVEL).exists()
    # A command that names a part of the grid still summarises all of it: the record keeps flat-a2c.
    assert figure4_main("--methods", "bot", *where)[LEVEL] == figures[LEVEL]
    assert {r["method"] for r in json.loads((archive / "results.json").read_text())} == {"flat-a2c", "bot"}
    # ... and a command for seed 2 alone still finds the evaluation-only bot under seed 1
    assert figure4_main("--methods", "flat-a2c", "--seeds", "2", *where)[LEVEL] == figures[LEVEL]
    assert f"{LEVEL}/bot-s" not in (archive / "figure4.md").read_text()


def test_summary_only_summarises_a_partial_grid_and_runs_nothing(tmp_path, monkeypatch):
    from jaxhrl.runs import grid as experiments

    calls = []
    monkeypatch.setattr(experiments, "execute", fake_run(calls))
    root, archive = tmp_path / "runs", tmp_path / "archive"
    figure4_main("--methods", "flat-a2c", "--seeds", "1", "--run-root", str(root), "--archive", str(archive))
    shutil.rmtree(root / LEVEL / "flat-a2c-s1")  # finished only in the archive now
    figures = figure4_main("--methods", "flat-a2c", "flat-ppo", "bot", "--seeds", "1", "2", "--summary-only",
                           "--run-root", str(root), "--archive", str(archive))
    assert len(calls) == 1
    assert set(figures[LEVEL]) == {"flat-a2c"}  # methods with no finished run are left out
    # the summary covers the whole grid, whichever part a command names: seeds 1 2 3
    assert figures[LEVEL]["flat-a2c"]["seeds"] == [1] and figures[LEVEL]["flat-a2c"]["missing_seeds"] == [2, 3]
    assert figures[LEVEL]["flat-a2c"]["success"]["ci95"] is None
    table = (archive / "figure4.md").read_text()
    assert "| flat-a2c | 1 | 512 | 4 |" in table
    assert f"{LEVEL}/flat-ppo-s2" in table and f"{LEVEL}/bot-s1" in table  # listed as not finished
    # fake runs record no CPU time
    assert "CPU time of the finished runs: 0.0 h over 0 of them (1 finished before" in table


def test_a_grid_of_some_methods_summarises_only_those(tmp_path, monkeypatch):
    from jaxhrl.runs import grid as experiments

    monkeypatch.setattr(experiments, "execute", fake_run([]))
    root, archive = tmp_path / "runs", tmp_path / "archive"
    figure4_main("--methods", "flat-a2c", "--summary-methods", "flat-a2c", "flat-ppo", "--seeds", "1",
                 "--run-root", str(root), "--archive", str(archive))
    missing = (archive / "figure4.md").read_text().split("Not finished yet")[1]
    assert f"{LEVEL}/flat-ppo-s1" in missing and f"{LEVEL}/flat-a2c-s2" in missing
    assert "bot-s1" not in missing and "dqn" not in missing  # outside this grid, not "not finished"
