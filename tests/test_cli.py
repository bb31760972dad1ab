"""End-to-end runs of train/skills.py and train/eval_skill.py with tiny budgets."""

import json
import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
TINY = [
    "--skill", "goto", "--env", "BabyAI-GoToObj-v0", "--view", "7", "--log-interval", "256",
    "--eval-episodes", "4", "--no-progress", "--ppo.num-envs", "8", "--ppo.num-steps", "16",
    "--ppo.recurrence", "8", "--ppo.minibatches", "2", "--ppo.epochs", "1", "--net.memory", "16",
    "--net.conv", "4", "8", "8", "--net.goal", "16",
]


# The persistent XLA cache of conftest.py, for the subprocesses too (repeat compiles become hits).
CACHE = {"JAX_COMPILATION_CACHE_DIR": str(ROOT / ".pytest_cache" / "jax"),
         "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0.2"}


def run(script, *args, timeout=300):
    """train/<script> in a subprocess (CPU, the shared XLA cache), output captured."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu", **CACHE}
    return subprocess.run([sys.executable, str(ROOT / "train" / script), *args], capture_output=True,
                          text=True, env=env, timeout=timeout)


@pytest.mark.slow
def test_tiny_training_run_writes_metrics_checkpoints_and_resumes(tmp_path):
    run_dir = tmp_path / "run"
    out = run("skills.py", *TINY, "--frames", "512", "--run-dir", str(run_dir))
    assert out.returncode == 0, out.stderr
    lines = [json.loads(ln) for ln in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [ln["frames"] for ln in lines] == [256, 512]
    for key in ("frames", "fps", "train/return_mean", "eval/success_rate", "eval/return_mean"):
        assert key in lines[-1], key
    assert 0.0 <= lines[-1]["eval/success_rate"] <= 1.0
    assert any((run_dir / "tensorboard").glob("events.out.tfevents.*"))
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == ["2", "4"]

    moved = tmp_path / "moved"  # a run folder keeps working after it is moved (e.g. into the repo)
    run_dir.rename(moved)
    run_dir = moved
    out = run("skills.py", *TINY, "--frames", "768", "--run-dir", str(run_dir), "--resume")
    assert out.returncode == 0, out.stderr
    lines = [json.loads(ln) for ln in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [ln["frames"] for ln in lines] == [256, 512, 768]
    assert lines[-1]["updates"] == 6

    out = run("skills.py", *TINY, "--frames", "768", "--run-dir", str(run_dir), "--resume")  # finished: no-op
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1])["frames"] == 768
    assert len((run_dir / "metrics.jsonl").read_text().splitlines()) == 3

    out = run("eval_skill.py", "--run-dir", str(run_dir), "--episodes", "5")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["env"] == "BabyAI-GoToObj-v0" and result["episodes"] == 5
    assert set(result) >= {"success_rate", "return_mean"}


BAD = [
    (["--skill", "goto", "--env", "BabyAI-NoSuchLevel-v0"], "unknown environment"),
    (["--skill", "jump", "--env", "BabyAI-GoToObj-v0"], "jump"),
    (["--skill", "goto", "--env", "BabyAI-GoToObj-v0", "--frames", "0"], "frames"),
    (["--skill", "goto", "--env", "BabyAI-GoToObj-v0", "--frames", "-5"], "frames"),
]


@pytest.mark.parametrize("args,needle", BAD)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, args, needle):
    sys.path.insert(0, str(ROOT / "train"))
    import skills

    run_dir = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_:
        skills.main([*args, "--run-dir", str(run_dir)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not run_dir.exists()


def test_unwritable_run_dir_is_rejected(tmp_path, capsys):
    sys.path.insert(0, str(ROOT / "train"))
    import skills

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(SystemExit) as exit_:
        skills.main(["--skill", "goto", "--env", "BabyAI-GoToObj-v0", "--run-dir", str(blocker / "run")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not writable" in err


def test_existing_run_needs_resume(tmp_path, capsys):
    sys.path.insert(0, str(ROOT / "train"))
    import skills

    (tmp_path / "metrics.jsonl").write_text("")
    with pytest.raises(SystemExit) as exit_:
        skills.main(["--skill", "goto", "--env", "BabyAI-GoToObj-v0", "--run-dir", str(tmp_path)])
    assert exit_.value.code == 2 and "--resume" in capsys.readouterr().err
    assert (tmp_path / "metrics.jsonl").read_text() == ""


@pytest.mark.slow
@pytest.mark.parametrize("overlap", [False, True])
def test_a_fixed_seed_gives_the_same_run(tmp_path, overlap):
    from jaxhrl import learners
    from jaxhrl.networks import NetworkConfig
    from jaxhrl.skill_training import SkillTrainConfig, train

    cfg = SkillTrainConfig(
        skill="goto", env="BabyAI-GoToLocalS5N2-v0", run_dir=tmp_path / "a", frames=256, view=7,
        log_interval=128, eval_episodes=4, progress=False, overlap=overlap,
        ppo=learners.PPOConfig(num_envs=4, num_steps=16, recurrence=8, minibatches=2, epochs=1),
        net=NetworkConfig(memory=16, conv=(4, 8, 8), goal=16),
    )
    train(cfg)
    train(SkillTrainConfig(**{**cfg.__dict__, "run_dir": tmp_path / "b"}))

    def lines(run):
        out = [json.loads(ln) for ln in (tmp_path / run / "metrics.jsonl").read_text().splitlines()]
        return [{k: v for k, v in ln.items() if k != "fps"} for ln in out]

    assert len(lines("a")) == 2 and lines("a") == lines("b")


@pytest.mark.slow
def test_curriculum_run_logs_scene_and_level_and_resumes(tmp_path):
    run_dir = tmp_path / "cur"
    args = [a for a in TINY if a not in ("--env", "BabyAI-GoToObj-v0")]
    args[args.index("goto")] = "open"
    out = run("skills.py", *args, "--frames", "512", "--run-dir", str(run_dir), "--curriculum.t-up", "0.0")
    assert out.returncode == 0, out.stderr
    lines = [json.loads(ln) for ln in (run_dir / "metrics.jsonl").read_text().splitlines()]
    # t_up = 0 advances after every interval: level 0 then level 1 of the first Open scene
    assert [(ln["curriculum/scene"], ln["curriculum/level"]) for ln in lines] == [(0, 0), (0, 1)]
    assert lines[0]["env"] == "JaxHRL-Open-1x2-N0-v0" and lines[1]["env"] == "JaxHRL-Open-1x2-N2-v0"
    assert all(ln["curriculum/event"] == "advance" for ln in lines)
    out = run("skills.py", *args, "--frames", "768", "--run-dir", str(run_dir), "--resume")
    assert out.returncode == 0, out.stderr
    lines = [json.loads(ln) for ln in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert (lines[-1]["curriculum/scene"], lines[-1]["curriculum/level"]) == (0, 2)  # resumed where it was


def test_warm_start_loads_another_runs_parameters_and_raises_the_pickup_bias(tmp_path, capsys):
    import dataclasses

    import jax
    import numpy as np

    from jaxhrl import skill_training
    from jaxhrl.checkpoint import Checkpointer

    sys.path.insert(0, str(ROOT / "train"))
    import skills

    source = tmp_path / "goto"
    skills.main([*TINY, "--frames", "256", "--run-dir", str(source)])
    warm = skill_training.WarmStartConfig(source, 2.5)
    cfg = dataclasses.replace(skill_training.read_config(source), skill="pickup", run_dir=tmp_path / "p",
                              warm_start=warm)
    _, fresh, *_ = skill_training.build(cfg)
    started = skill_training.warm_start(fresh, cfg)
    saved = Checkpointer(source / "checkpoints").restore(fresh)[0].params
    bias = np.asarray(saved["params"]["actor_out"]["bias"]).copy()
    bias[3] += 2.5  # Actions.pickup
    np.testing.assert_allclose(started.params["params"]["actor_out"]["bias"], bias, rtol=1e-6)
    loaded = dict(jax.tree_util.tree_leaves_with_path(started.params))
    for path, leaf in jax.tree_util.tree_leaves_with_path(saved):
        if "actor_out" not in jax.tree_util.keystr(path):
            np.testing.assert_array_equal(leaf, loaded[path])
    assert int(started.step) == 0  # a fresh optimiser: frames count from 0
    # the saved config records where it started; another --net is refused before anything is written
    assert skill_training.config_from_json(skill_training.config_to_json(cfg)).warm_start.run == source
    with pytest.raises(SystemExit) as exit_:
        skills.main([*TINY, "--net.memory", "32", "--warm-start.run", str(source), 
                     "--run-dir", str(tmp_path / "y")])
    assert exit_.value.code == 2 and "--net" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()
