"""Damage and misuse a new user meets: model files that are no GGUF, outputs that cannot be
written, the wrong kind of run, checkpoints with flipped bytes, damaged or deleted metrics,
config.json with wrong types, and connection settings given on --resume. Each is one line and
exit 2 before any work, or a fallback that says what it did and loses nothing."""

import dataclasses
import json
import pathlib
import shutil

import jax.numpy as jnp
import optax
import pytest
from flax.training.train_state import TrainState

from jaxhrl.planner.config import PlannerTrainConfig
from jaxhrl.runs import config as run_config
from jaxhrl.runs.checkpoint import Checkpointer
from jaxhrl.runs.scaffold import Run
from jaxhrl.skills.frozen import DEFAULT_SKILLS_DIR
from jaxhrl.teachers.backends import smollm2_path


def _refused(main, args, capsys) -> str:
    """``main(args)`` exits 2 with one line on stderr, which is returned."""
    with pytest.raises(SystemExit) as exit_:
        main(args)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def _planner_run(tmp_path) -> pathlib.Path:
    """A folder holding a planner run's config.json and a checkpoints folder."""
    run_dir = tmp_path / "planner"
    (run_dir / "checkpoints").mkdir(parents=True)
    run_config.save(PlannerTrainConfig(run_dir=run_dir), run_dir)
    return run_dir


# ------------------------------------------------------------------ model files, outputs, kinds


@pytest.mark.parametrize("content", ["text", "head", "cut"])
def test_a_model_file_that_is_no_whole_gguf_is_refused_before_any_work(tmp_path, capsys, content):
    from jaxhrl.programs import planner

    model = tmp_path / "model.gguf"
    whole = pathlib.Path(smollm2_path())
    if content == "text":
        model.write_bytes(b"not a model\n" * 10)
    else:  # cut inside its header, or 4 KiB short of its last tensor's end
        with whole.open("rb") as f:
            model.write_bytes(f.read(65536 if content == "head" else whole.stat().st_size - 4096))
    run_dir = tmp_path / "run"
    err = _refused(planner.main, ["--llm.model-path", str(model), "--run-dir", str(run_dir)], capsys)
    assert "--llm.model-path" in err and ("no GGUF header" in err if content == "text" else "cut short" in err)
    assert not run_dir.exists()


def test_the_shipped_model_passes_the_gguf_check():
    from jaxhrl.teachers import gguf

    gguf.check(smollm2_path())


def test_an_unwritable_gif_is_refused_before_the_evaluation(tmp_path, capsys):
    from jaxhrl.programs import eval_planner

    err = _refused(eval_planner.main, ["--run-dir", str(_planner_run(tmp_path)), "--episodes", "2",
                                       "--gif", "/proc/x.gif"], capsys)
    assert err.startswith("error: --gif /proc/x.gif: cannot write in /proc")


def test_ship_skill_refuses_an_unwritable_dest_and_a_planner_run(tmp_path, capsys):
    from jaxhrl.programs import ship_skill

    err = _refused(ship_skill.main, ["--run-dir", str(DEFAULT_SKILLS_DIR / "goto"), "--dest", "/proc/x"], capsys)
    assert "--dest" in err and "cannot write in /proc" in err
    dest = tmp_path / "shipped"
    err = _refused(ship_skill.main, ["--run-dir", str(_planner_run(tmp_path)), "--dest", str(dest)], capsys)
    assert "is a planner run, not a skill run" in err and not dest.exists()


def test_the_evaluations_name_the_kind_of_run_they_were_given(tmp_path, capsys):
    from jaxhrl.programs import eval_planner, eval_skill

    err = _refused(eval_skill.main, ["--run-dir", str(_planner_run(tmp_path))], capsys)
    assert "is a planner run, not a skill run (train/eval_planner.py evaluates it)" in err
    err = _refused(eval_planner.main, ["--run-dir", str(DEFAULT_SKILLS_DIR / "goto")], capsys)
    assert "is a skill run, not a planner run (train/eval_skill.py evaluates it)" in err


# ------------------------------------------------------------------ checkpoints and metrics


def _state(scale: float = 1.0) -> TrainState:
    """A train state with one array large enough that orbax stores it apart from its metadata."""
    params = {"w": jnp.arange(300_000, dtype=jnp.float32) * scale, "b": jnp.ones(8)}
    return TrainState.create(apply_fn=None, params=params, tx=optax.sgd(0.1))


def _flip(step_dir: pathlib.Path) -> None:
    """64 bytes flipped in the middle of the checkpoint's largest file (its array data)."""
    data = max((f for f in step_dir.rglob("*") if f.is_file()), key=lambda f: f.stat().st_size)
    raw = bytearray(data.read_bytes())
    mid = len(raw) // 2
    raw[mid:mid + 64] = bytes(b ^ 0xFF for b in raw[mid:mid + 64])
    data.write_bytes(bytes(raw))


def test_a_checkpoint_with_flipped_bytes_fails_its_checksum_and_the_older_one_is_read(tmp_path, capsys):
    from jaxhrl.runs.checkpoint import CheckpointError

    folder = tmp_path / "checkpoints"
    ckpt = Checkpointer(folder)
    ckpt.save(1, _state(1.0), {"frames": 1})
    ckpt.save(2, _state(2.0), {"frames": 2})
    ckpt.close()
    _flip(folder / "2")
    ckpt = Checkpointer(folder)  # a new process's view: what orbax reads back from the disk
    with pytest.raises(CheckpointError, match="fails its checksum"):
        ckpt.restore(_state(), 2)
    restored, host = ckpt.restore(_state(), 1)
    assert host == {"frames": 1} and float(restored.params["w"][3]) == 3.0
    params, step = ckpt.restore_params_and_step()
    assert step == 1 and float(params["w"][3]) == 3.0
    assert "fails its checksum" in capsys.readouterr().err
    ckpt.close()


@dataclasses.dataclass(frozen=True)
class _RunConfig:
    run_dir: pathlib.Path
    frames: int = 300
    resume: bool = False
    progress: bool = False


def _logged_run(run_dir: pathlib.Path) -> list[dict]:
    """Three intervals committed by the run scaffold; their metrics lines."""
    run = Run(_RunConfig(run_dir), "test")
    state, host, _ = run.start(_state(), {"frames": 0})
    lines = []
    for frames in (100, 200, 300):
        lines.append({"frames": frames, "loss": frames / 7})
        run.commit(state, {"frames": frames}, lines[-1])
    run.close()
    return lines


@pytest.mark.parametrize("damage", ["garbled", "deleted"])
def test_metrics_lines_are_rebuilt_from_the_kept_checkpoints(tmp_path, capsys, damage):
    run_dir = tmp_path / "run"
    lines = _logged_run(run_dir)
    path = run_dir / "metrics.jsonl"
    if damage == "garbled":
        text = path.read_text().splitlines()
        path.write_text("\n".join([text[0], text[1][:9] + "\x00garbled", text[2]]) + "\n")
    else:
        path.unlink()
    capsys.readouterr()
    run = Run(_RunConfig(run_dir, resume=True), "test")
    _, host, _ = run.start(_state(), {"frames": 0})
    run.close()
    assert host["frames"] == 300
    assert [json.loads(ln) for ln in path.read_text().splitlines()] == lines
    err = capsys.readouterr().err
    assert "restored from their checkpoints" in err and ("100, 200" in err if damage == "deleted" else "200" in err)


# ------------------------------------------------------------------ config.json and --resume


@pytest.mark.parametrize("key,value,words", [("seed", "one", "expected an integer"),
                                             ("log_interval", [2000], "expected an integer"),
                                             ("eval_episodes", None, "expected an integer"),
                                             ("mask_absent", 1, "expected true or false"),
                                             ("gamma", "0.9", "expected a number")])
def test_a_config_json_with_wrong_types_is_one_line_exit_2(tmp_path, capsys, key, value, words):
    from jaxhrl.programs import planner

    run_dir = _planner_run(tmp_path)
    data = json.loads((run_dir / "config.json").read_text())
    data[key] = value
    (run_dir / "config.json").write_text(json.dumps(data))
    with pytest.raises(run_config.ConfigError, match=f"config.{key}: {words}"):
        run_config.load(PlannerTrainConfig, run_dir)
    err = _refused(planner.main, ["--run-dir", str(run_dir), "--resume"], capsys)
    assert f"config.{key}: {words}" in err


def test_connection_settings_given_on_resume_apply_and_say_so(tmp_path, capsys):
    from jaxhrl.runs import cli
    from jaxhrl.teachers.cache import LLMConfig

    run_dir = _planner_run(tmp_path)
    saved = run_config.load(PlannerTrainConfig, run_dir)
    llm = LLMConfig(base_url="http://127.0.0.1:9/v1", api_key_env="OTHER_KEY", timeout=5.0)
    given = PlannerTrainConfig(run_dir=run_dir, resume=True, frames=400_000, llm=llm)
    cfg = cli.resume_or_new(given)
    assert (cfg.llm.base_url, cfg.llm.api_key_env, cfg.llm.timeout) == ("http://127.0.0.1:9/v1", "OTHER_KEY", 5.0)
    assert cfg.frames == 400_000 and dataclasses.replace(cfg, llm=saved.llm, frames=saved.frames, resume=False) == \
        dataclasses.replace(saved, run_dir=run_dir)
    notes = capsys.readouterr().err.strip().splitlines()
    assert notes == [f"note: {opt} given with --resume replaces the saved run's"
                     for opt in ("--llm.base-url", "--llm.api-key-env", "--llm.timeout")]
    assert "9/v1" not in " ".join(notes)  # the address is not echoed


def test_settings_that_change_results_are_refused_on_resume(tmp_path, capsys):
    from jaxhrl.programs import planner

    run_dir = _planner_run(tmp_path)
    before = (run_dir / "config.json").read_text()
    err = _refused(planner.main, ["--run-dir", str(run_dir), "--resume", "--bonus", "0.5"], capsys)
    assert "--bonus 0.5 differs from the resumed run's 0.1" in err
    assert (run_dir / "config.json").read_text() == before
    shutil.rmtree(run_dir)
