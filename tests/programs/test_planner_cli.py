"""End-to-end runs of train/planner.py and train/eval_planner.py with tiny budgets."""

import json

import pytest
from support import last_line
from support import run as cli_run

TINY = [
    "--env", "BabyAI-GoToObj-v0", "--num-envs", "4", "--log-interval", "256", "--eval-episodes", "2",
    "--no-progress", "--dqn.warmup", "4", "--dqn.batch-size", "8", "--net.embed", "8", "--net.cell", "8",
    "--net.hidden", "32", "--net.goal", "16", "--net.word-embed", "8",
]


def run(script, *args):
    return cli_run(script, *args, timeout=600)


def lines_of(run_dir):
    return [json.loads(ln) for ln in (run_dir / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_tiny_planner_run_writes_metrics_checkpoints_resumes_and_evaluates(tmp_path):
    run_dir = tmp_path / "run"
    out = run("planner.py", *TINY, "--teacher", "bot", "--frames", "512", "--run-dir", str(run_dir))
    assert out.returncode == 0, out.stderr
    lines = lines_of(run_dir)
    assert [ln["frames"] for ln in lines] == [256, 512]
    for key in ("frames", "fps", "eval/success_rate", "eval/return_mean", "planner/epsilon",
                "teacher/label_fraction", "loss/loss"):
        assert key in lines[-1], key
    assert lines[-1]["teacher/blocked_s"] < 60 and lines[-1]["planner/grad_steps"] > 0
    assert any((run_dir / "tensorboard").glob("events.out.tfevents.*"))
    assert sorted(p.name for p in (run_dir / "replay").iterdir()) == ["256.npz", "512.npz"]  # one per checkpoint
    assert sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir()) == [256, 512]

    out = run("planner.py", *TINY, "--frames", "768", "--run-dir", str(run_dir), "--resume")
    assert out.returncode == 0, out.stderr
    resumed = lines_of(run_dir)
    assert [ln["frames"] for ln in resumed] == [256, 512, 768]
    assert resumed[-1]["planner/options"] > lines[-1]["planner/options"]
    # The oracle's labels came back from its file: the replay's states keep them after a resume.
    assert (run_dir / "bot_labels.sqlite").exists()
    assert resumed[-1]["teacher/labels"] >= lines[-1]["teacher/labels"] > 0
    assert json.loads((run_dir / "config.json").read_text())["teacher"] == "bot"  # the saved config won

    gif = tmp_path / "episode.gif"
    out = run("eval_planner.py", "--run-dir", str(run_dir), "--episodes", "3", "--gif", str(gif),
              "--oracle-agreement")
    assert out.returncode == 0, out.stderr
    result = last_line(out.stdout)
    assert result["env"] == "BabyAI-GoToObj-v0" and result["episodes"] == 3
    assert 0.0 <= result["success_rate"] <= 1.0 and "return_mean" in result
    assert 0.0 <= result["oracle_agreement"] <= result["oracle_skill_agreement"] <= 1.0
    from PIL import Image

    with Image.open(gif) as image:
        assert image.n_frames > 1


@pytest.mark.slow
@pytest.mark.parametrize("advice,logged", [("prior", ["loss/prior_accuracy"]), ("prior-select", ["select/eval_head"]),
                                           ("select", ["select/eval_head"]),
                                           # tiebreak-select is the default, which the runs above use;
                                           # here with its third head playing what it wins
                                           ("tiebreak-select", ["select/imitation_share"]),
                                           ("tiebreak", ["loss/prior_near", "loss/prior_near_q_best",
                                                         "tiebreak/followed"])])
def test_each_way_of_hearing_the_teacher_trains_and_its_run_evaluates(tmp_path, advice, logged):
    run_dir = tmp_path / "run"
    extra = {"tiebreak": ["--tiebreak-budget", "0.05", "--tiebreak-relative"],  # options tried once each
             "tiebreak-select": ["--imitation-plays", "--probe-envs", "1"]}.get(advice, [])
    out = run("planner.py", *TINY, "--teacher", "mission", "--advice", advice, "--frames", "512",
              "--run-dir", str(run_dir), *extra)
    assert out.returncode == 0, out.stderr
    line = lines_of(run_dir)[-1]
    taught_directly = advice in ("direct", "q-filter", "select")
    assert all(line[key] is not None for key in logged)
    assert ("select/imitation_probe" in line) == (advice == "tiebreak-select")  # --probe-envs' scores
    assert line["planner/bonus_scale"] == (0.1 if taught_directly else 0.0)
    out = run("eval_planner.py", "--run-dir", str(run_dir), "--episodes", "2")
    assert out.returncode == 0, out.stderr
    assert last_line(out.stdout)["episodes"] == 2


@pytest.mark.slow
@pytest.mark.parametrize("env_id,episodes", [("BabyAI-GoToObj-v0", 4), ("BabyAI-GoToLocal-v0", 4),
                                             ("BabyAI-GoToImpUnlock-v0", 2)])
def test_bot_planner_prints_the_evaluation_line_on_any_grid(env_id, episodes, capsys):
    from jaxhrl.programs import planner

    line = planner.main(["--planner", "bot", "--env", env_id, "--eval-episodes", str(episodes)])
    printed = last_line(capsys.readouterr().out)
    assert printed == line and line["env"] == env_id and line["episodes"] == episodes
    assert 0.0 <= line["success_rate"] <= 1.0 and line["options_mean"] >= 1


@pytest.mark.slow
def test_a_fixed_seed_gives_the_same_planner_run(tmp_path):
    for name in ("a", "b"):
        out = run("planner.py", *TINY, "--teacher", "none", "--frames", "256", "--run-dir", str(tmp_path / name))
        assert out.returncode == 0, out.stderr

    def strip(run_dir):
        return [{k: v for k, v in ln.items() if k != "fps" and not k.startswith("time/")}  # wall-clock figures
                for ln in lines_of(run_dir)]

    assert strip(tmp_path / "a") == strip(tmp_path / "b")


BAD = [
    (["--env", "BabyAI-NoSuchLevel-v0"], "unknown environment"),
    (["--teacher", "gpt9"], "gpt9"),
    (["--frames", "0"], "frames"),
    (["--skills-dir", "/nonexistent"], "skills-dir"),
    (["--llm.backend", "openai"], "base-url"),
    (["--llm.model-path", "/nonexistent.gguf"], "model-path"),
    (["--teacher", "none", "--advice", "q-filter"], "needs a teacher"),
    (["--teacher", "mission", "--advice", "trust"], "trust"),
    (["--teacher", "mission", "--advice", "q-filter", "--filter-delta", "-0.1"], "filter"),
    (["--teacher", "mission", "--advice", "tiebreak", "--probe-envs", "2"], "probe-envs"),
    (["--teacher", "mission", "--probe-envs", "16"], "probe-envs"),
]


@pytest.mark.parametrize("args,needle", BAD)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, args, needle):
    from jaxhrl.programs import planner

    run_dir = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_:
        planner.main([*args, "--run-dir", str(run_dir)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not run_dir.exists()


def test_a_skill_set_with_a_bad_temperature_file_is_refused(tmp_path, capsys):
    import shutil

    from jaxhrl.programs import planner
    from jaxhrl.skills import frozen

    skills_dir = tmp_path / "skills"
    for skill in ("goto", "open", "pickup", "unlock"):  # the configs are what validation reads
        (skills_dir / skill).mkdir(parents=True)
        shutil.copy(frozen.DEFAULT_SKILLS_DIR / skill / "config.json", skills_dir / skill)
    (skills_dir / frozen.SET_FILE).write_text('{"temperature": 0}')
    with pytest.raises(SystemExit) as exit_:
        planner.main(["--skills-dir", str(skills_dir), "--run-dir", str(tmp_path / "out")])
    assert exit_.value.code == 2 and "temperature must be a positive number" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
