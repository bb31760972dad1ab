"""The run scaffold's logs: metrics.jsonl (null, never NaN; cut back on resume) and TensorBoard
(purged from the resumed step on, that step logged again); and planner checkpoints from the first
log interval on, warm-up included."""

import json
import math
import struct

import pytest

from jaxhrl.runs.metrics import MetricsWriter


def tensorboard_events(run_dir):
    """(file, step, scalar tags or "purge") of every event file in run_dir/tensorboard, in order."""
    from tensorboardX.proto import event_pb2

    out = []
    for path in sorted((run_dir / "tensorboard").glob("events.out.tfevents.*")):
        data = path.read_bytes()
        at = 0
        while at < len(data):  # TFRecord: length, crc, payload, crc
            (length,) = struct.unpack("<Q", data[at:at + 8])
            event = event_pb2.Event.FromString(data[at + 12:at + 12 + length])
            at += 12 + length + 4
            if event.HasField("session_log") and event.session_log.status == event_pb2.SessionLog.START:
                out.append((path.name, event.step, "purge"))
            elif event.HasField("summary"):
                out.append((path.name, event.step, tuple(v.tag for v in event.summary.value)))
    return out


def test_nan_is_written_as_null_and_a_resume_cuts_metrics_and_tensorboard_back(tmp_path):
    writer = MetricsWriter(tmp_path)
    for frames in (256, 512, 768):
        writer.write({"frames": frames, "teacher/latency_p50": math.nan, "eval/success_rate": frames / 1000})
    writer.close()
    text = (tmp_path / "metrics.jsonl").read_text()
    assert "NaN" not in text  # not JSON: other readers reject it
    assert json.loads(text.splitlines()[0]) == {"frames": 256, "teacher/latency_p50": None, "eval/success_rate": 0.256}

    # resumed from the checkpoint of 512, whose own line it holds: 768 is dropped, 512 restored
    resumed = {"frames": 512, "teacher/latency_p50": None, "eval/success_rate": 0.5}
    MetricsWriter(tmp_path, resume_frames=512, resume_line=resumed).close()
    assert [json.loads(ln) for ln in (tmp_path / "metrics.jsonl").read_text().splitlines()] == [
        {"frames": 256, "teacher/latency_p50": None, "eval/success_rate": 0.256}, resumed]
    events = tensorboard_events(tmp_path)
    first, second = sorted({name for name, *_ in events})
    assert [(step, tags) for name, step, tags in events if name == first] == [
        (256, ("eval/success_rate",)), (512, ("eval/success_rate",)), (768, ("eval/success_rate",))]
    # the new file purges steps >= 512 of the old one (TensorBoard's purge_step) and logs 512 again
    assert [(step, tags) for name, step, tags in events if name == second] == [
        (512, "purge"), (512, ("eval/success_rate",))]


def test_a_resume_without_a_checkpoint_drops_the_lines_a_cut_run_left(tmp_path):
    (tmp_path / "metrics.jsonl").write_text('{"frames": 256}\n{"frames": 512, "fp')
    MetricsWriter(tmp_path, resume_frames=0).close()
    assert (tmp_path / "metrics.jsonl").read_text() == ""


@pytest.mark.slow
def test_planner_checkpoints_every_interval_of_warm_up_and_never_trains_a_finished_run_again(tmp_path):
    from support import last_line, run

    args = ["--env", "BabyAI-GoToObj-v0", "--num-envs", "4", "--log-interval", "256", "--eval-episodes", "1",
            "--no-progress", "--teacher", "none", "--dqn.warmup", "100000", "--dqn.buffer-size", "100000",
            "--net.embed", "8", "--net.cell", "8", "--net.hidden", "32", "--net.goal", "16",
            "--net.word-embed", "8", "--frames", "512", "--run-dir", str(tmp_path)]
    out = run("planner.py", *args)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = [json.loads(ln) for ln in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [ln["planner/grad_steps"] for ln in lines] == [0, 0]  # all of it warm-up
    assert sorted(int(p.name) for p in (tmp_path / "checkpoints").iterdir()) == [256, 512]
    assert sorted(p.name for p in (tmp_path / "replay").iterdir()) == ["256.npz", "512.npz"]
    before = (tmp_path / "metrics.jsonl").read_text()
    again = run("planner.py", *args, "--resume")
    assert again.returncode == 0, again.stderr[-3000:]
    assert last_line(again.stdout) == lines[-1]
    assert (tmp_path / "metrics.jsonl").read_text() == before
    assert sorted(int(p.name) for p in (tmp_path / "checkpoints").iterdir()) == [256, 512]
