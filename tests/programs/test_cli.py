"""End-to-end runs of train/skills.py and train/eval_skill.py with tiny budgets."""

import json

import pytest
from support import TINY, last_line, run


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
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == ["256", "512"]  # numbered by frames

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
    assert last_line(out.stdout)["frames"] == 768
    assert len((run_dir / "metrics.jsonl").read_text().splitlines()) == 3

    out = run("eval_skill.py", "--run-dir", str(run_dir), "--episodes", "5")
    assert out.returncode == 0, out.stderr
    result = last_line(out.stdout)
    assert result["env"] == "BabyAI-GoToObj-v0" and result["episodes"] == 5
    assert set(result) >= {"success_rate", "return_mean"}


BAD = [
    (["--skill", "goto", "--env", "BabyAI-NoSuchLevel-v0"], "unknown environment"),
    (["--skill", "jump", "--env", "BabyAI-GoToObj-v0"], "jump"),
    (["--skill", "goto", "--env", "BabyAI-GoToObj-v0", "--frames", "0"], "frames"),
    (["--skill", "goto", "--env", "BabyAI-GoToObj-v0", "--frames", "-5"], "frames"),
    (["--recipe", "ppo-curriculum", "--skill", "goto", "--env", "BabyAI-GoToObj-v0", "--net.plan-steps", "16"],
     "--net.arch grid"),
    (["--recipe", "nope", "--skill", "goto"], "--recipe must be one of"),
]


@pytest.mark.parametrize("args,needle", BAD)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, args, needle):
    from jaxhrl.programs import skills

    run_dir = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_:
        skills.main([*args, "--run-dir", str(run_dir)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not run_dir.exists()


def test_unwritable_run_dir_is_rejected(tmp_path, capsys):
    from jaxhrl.programs import skills

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(SystemExit) as exit_:
        skills.main(["--skill", "goto", "--env", "BabyAI-GoToObj-v0", "--run-dir", str(blocker / "run")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not writable" in err


def test_existing_run_needs_resume(tmp_path, capsys):
    from jaxhrl.programs import skills

    (tmp_path / "metrics.jsonl").write_text('{"frames": 256}\n')
    with pytest.raises(SystemExit) as exit_:
        skills.main(["--skill", "goto", "--env", "BabyAI-GoToObj-v0", "--run-dir", str(tmp_path)])
    assert exit_.value.code == 2 and "--resume" in capsys.readouterr().err
    assert (tmp_path / "metrics.jsonl").read_text() == '{"frames": 256}\n'


def test_a_run_killed_before_its_first_checkpoint_does_not_block_a_new_one(tmp_path):
    from jaxhrl.programs import skills

    (tmp_path / "config.json").write_text("{}")  # what a SIGKILL during start-up leaves
    (tmp_path / "metrics.jsonl").write_text("")
    assert skills.main([*TINY, "--frames", "256", "--run-dir", str(tmp_path)])["frames"] == 256


@pytest.mark.slow
@pytest.mark.parametrize("overlap", [False, True])
def test_a_fixed_seed_gives_the_same_run(tmp_path, overlap):
    from jaxhrl.nets.actor_critic import NetworkConfig
    from jaxhrl.rl import learners
    from jaxhrl.skills.config import SkillTrainConfig
    from jaxhrl.skills.training import train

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

    from jaxhrl.programs import skills
    from jaxhrl.runs import config as run_config
    from jaxhrl.runs.checkpoint import Checkpointer
    from jaxhrl.skills import config as skill_config
    from jaxhrl.skills import training as skill_training

    source = tmp_path / "goto"
    skills.main([*TINY, "--frames", "256", "--run-dir", str(source)])
    warm = skill_config.WarmStartConfig(source, 2.5)
    cfg = dataclasses.replace(skill_config.read_config(source), skill="pickup", run_dir=tmp_path / "p",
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
    assert run_config.from_json(skill_config.SkillTrainConfig, run_config.to_json(cfg)).warm_start.run == source
    with pytest.raises(SystemExit) as exit_:
        skills.main([*TINY, "--net.memory", "32", "--warm-start.run", str(source), 
                     "--run-dir", str(tmp_path / "y")])
    assert exit_.value.code == 2 and "--net" in capsys.readouterr().err
    assert not (tmp_path / "y").exists()


def test_critic_warmup_moves_only_the_critic_head_then_ppo_takes_over(tmp_path):
    import json

    import jax
    import numpy as np

    from jaxhrl.programs import skills
    from jaxhrl.rl import learners
    from jaxhrl.runs.checkpoint import Checkpointer

    source, tuned = tmp_path / "src", tmp_path / "tuned"
    skills.main([*TINY, "--frames", "256", "--run-dir", str(source)])
    args = [*TINY, "--warm-start.run", str(source), "--ppo.critic-warmup", "256", "--run-dir", str(tuned)]
    skills.main([*args, "--frames", "256"])

    def params(run_dir):
        checkpointer = Checkpointer(run_dir / "checkpoints")
        try:
            return dict(jax.tree_util.tree_leaves_with_path(checkpointer.restore_params()))
        finally:
            checkpointer.close()

    before, after = params(source), params(tuned)
    assert any(not np.array_equal(after[p], leaf) for p, leaf in before.items() if learners.in_critic_head(p))
    for path, leaf in before.items():
        if not learners.in_critic_head(path):
            np.testing.assert_array_equal(after[path], leaf)
    skills.main([*args, "--frames", "512", "--resume"])  # past the warm-up: PPO moves the policy too
    lines = [json.loads(ln) for ln in (tuned / "metrics.jsonl").read_text().splitlines()]
    assert [(ln["frames"], ln["phase"]) for ln in lines] == [(256, "critic warm-up"), (512, "ppo")]
    actor = next(p for p in before if "actor_out" in jax.tree_util.keystr(p))
    assert not np.array_equal(params(tuned)[actor], before[actor])


def test_a_shipped_copy_keeps_the_parameters_alone_and_loads_like_its_run(tmp_path, capsys):
    import jax
    import numpy as np

    from jaxhrl.programs import ship_skill, skills
    from jaxhrl.runs.checkpoint import Checkpointer
    from jaxhrl.skills.training import load_policy

    source, dest = tmp_path / "goto", tmp_path / "shipped" / "goto"
    skills.main([*TINY, "--frames", "256", "--run-dir", str(source)])
    capsys.readouterr()
    line = ship_skill.main(["--run-dir", str(source), "--dest", str(dest)])
    assert last_line(capsys.readouterr().out) == line
    assert line["step"] == 256 and sorted(p.name for p in dest.iterdir()) == ["checkpoints", "config.json",
                                                                               "metrics.jsonl"]
    run_bytes = sum(f.stat().st_size for f in (source / "checkpoints" / "256").rglob("*") if f.is_file())
    assert line["bytes"] < run_bytes  # no optimiser state
    saved = Checkpointer(source / "checkpoints").restore_params()
    _, _, params, _ = load_policy(dest)
    for (path, a), (_, b) in zip(jax.tree_util.tree_leaves_with_path(saved), jax.tree_util.tree_leaves_with_path(params)):
        np.testing.assert_array_equal(a, b, err_msg=jax.tree_util.keystr(path))
    # an existing destination or a folder without a run is refused, nothing written
    for args, needle in ((["--run-dir", str(source), "--dest", str(dest)], "exists"),
                         (["--run-dir", str(tmp_path), "--dest", str(tmp_path / "x")], "no run folder")):
        capsys.readouterr()
        with pytest.raises(SystemExit) as exit_:
            ship_skill.main(args)
        assert exit_.value.code == 2 and needle in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    # a shipped folder has no optimiser state: --resume says so and points to a warm start
    before = sorted(str(p) for p in dest.rglob("*"))
    with pytest.raises(SystemExit) as exit_:
        skills.main([*TINY, "--frames", "512", "--run-dir", str(dest), "--resume"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "shipped skill" in err and "--warm-start.run" in err
    assert sorted(str(p) for p in dest.rglob("*")) == before
