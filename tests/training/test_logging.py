"""MetricsLogger (JSONL + TensorBoard event files), read_jsonl, ProgressBar."""

from __future__ import annotations

import io
import json
import math
import struct
import sys

import jax.numpy as jnp
import numpy as np
import pytest
from tensorboardX.proto import event_pb2

from viploco.training.logging import MetricsLogger, ProgressBar, read_jsonl, reduce_metric


def read_events(tb_dir) -> list[event_pb2.Event]:
    """Parse TFRecord event files: [u64 length][u32 crc][data][u32 crc] per record."""
    events = []
    for path in sorted(tb_dir.glob("events.out.tfevents.*")):
        buf = path.read_bytes()
        pos = 0
        while pos < len(buf):
            (n,) = struct.unpack("<Q", buf[pos:pos + 8])
            events.append(event_pb2.Event.FromString(buf[pos + 12:pos + 12 + n]))
            pos += 12 + n + 4
    return events


def scalars(events) -> dict[tuple[str, int], float]:
    return {(v.tag, e.step): v.simple_value for e in events for v in e.summary.value}


def test_reduce_metric_rules():
    assert reduce_metric("loss", jnp.float32(0.5)) == 0.5
    assert reduce_metric("env_steps", np.int64(7)) == 7 and isinstance(
        reduce_metric("env_steps", np.int64(7)), int)
    assert reduce_metric("done", True) == 1
    assert reduce_metric("reward/x", np.array([1.0, 2.0, 6.0])) == 3.0
    assert reduce_metric("level_per_type", np.array([[1.0, 3.0], [0.0, 0.0], [2.0, 2.0]])) == [
        2.0, 0.0, 2.0]
    assert math.isnan(reduce_metric("x", np.array([1.0, np.nan])))
    with pytest.raises(TypeError, match="'name' is not numeric"):
        reduce_metric("name", "go1")


def test_jsonl_and_tensorboard(tmp_path):
    labels = ["flat", "stairs", "gap"]
    with MetricsLogger(tmp_path, per_type_labels=labels) as log:
        rec = log.log(0, {"loss/total": jnp.float32(1.5), "env_steps": 4096,
                          "reward/lin_vel": jnp.asarray([1.0, 3.0]),
                          "level_per_type": jnp.asarray([0.0, 1.0, 2.5]),
                          "loss/value": float("nan"), "grad_norm": np.float32(np.inf)})
        log.log(1, {"loss/total": 0.25, "env_steps": 8192})
    assert rec["loss/total"] == 1.5 and math.isnan(rec["loss/value"])

    lines = (tmp_path / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 2
    first = json.loads(lines[0], parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert first["step"] == 0 and first["wall_time"] > 1.6e9
    assert first["loss/total"] == 1.5 and first["env_steps"] == 4096
    assert first["reward/lin_vel"] == 2.0
    assert first["level_per_type"] == [0.0, 1.0, 2.5]
    assert first["loss/value"] is None and first["grad_norm"] is None
    assert list(first)[:2] == ["step", "wall_time"]

    records = read_jsonl(tmp_path / "metrics.jsonl")
    assert [r["step"] for r in records] == [0, 1]
    assert math.isnan(records[0]["loss/value"]) and records[1]["loss/total"] == 0.25
    assert read_jsonl(tmp_path / "metrics.jsonl", null_as_nan=False)[0]["loss/value"] is None

    events = read_events(tmp_path / "tb")
    assert events, "no TensorBoard event file"
    got = scalars(events)
    assert got[("loss/total", 0)] == 1.5 and got[("loss/total", 1)] == 0.25
    assert got[("env_steps", 1)] == 8192.0
    assert got[("level_per_type/stairs", 0)] == 1.0 and got[("level_per_type/gap", 0)] == 2.5
    assert math.isnan(got[("loss/value", 0)]) and math.isinf(got[("grad_norm", 0)])


def test_resume_drops_lines_after_the_checkpoint(tmp_path):
    with MetricsLogger(tmp_path) as log:
        for step in range(5):
            log.log(step, {"x": float(step)})
    with open(tmp_path / "metrics.jsonl", "a") as f:
        f.write('{"step": 5, "x": 5.')                 # crash mid-line
    with MetricsLogger(tmp_path, resume_step=2) as log:
        log.log(3, {"x": 30.0})
    records = read_jsonl(tmp_path / "metrics.jsonl")
    assert [(r["step"], r["x"]) for r in records] == [(0, 0.0), (1, 1.0), (2, 2.0), (3, 30.0)]
    # TensorBoard: the resumed writer starts with a purge marker at step 3.
    events = read_events(tmp_path / "tb")
    assert any(e.HasField("session_log") and e.session_log.status == e.session_log.START
               and e.step == 3 for e in events)


def test_errors_and_truncated_file(tmp_path):
    log = MetricsLogger(tmp_path, tensorboard=False)
    with pytest.raises(ValueError, match="'step' is reserved"):
        log.log(0, {"step": 1.0})
    log.log(0, {"x": 1.0})
    log.close()
    log.close()                                          # idempotent
    with pytest.raises(RuntimeError, match="after close"):
        log.log(1, {"x": 1.0})
    assert not (tmp_path / "tb").exists()
    path = tmp_path / "metrics.jsonl"
    path.write_text(path.read_text() + '{"step": 1, "x"')
    with pytest.warns(UserWarning, match="truncated last line"):
        assert len(read_jsonl(path)) == 1
    path.write_text('{"step": 0}\nnot json\n{"step": 2}\n')
    with pytest.raises(ValueError, match="line 2 is not valid JSON"):
        read_jsonl(path)


def test_without_tensorboard_packages_jsonl_still_works(tmp_path, monkeypatch):
    for mod in ("tensorboardX", "tensorboardX.event_file_writer", "tensorboardX.proto",
                "tensorboard", "tensorboard.compat.proto",
                "tensorboard.summary.writer.event_file_writer"):
        monkeypatch.setitem(sys.modules, mod, None)     # makes `import mod` fail
    with pytest.warns(UserWarning, match="neither tensorboardX nor tensorboard"):
        log = MetricsLogger(tmp_path)
    with log:
        log.log(0, {"x": 1.0})
    assert read_jsonl(tmp_path / "metrics.jsonl")[0]["x"] == 1.0
    assert not (tmp_path / "tb").exists()


def test_progress_bar_shows_rate_return_level():
    out = io.StringIO()
    with ProgressBar(10, start=4, file=out) as bar:
        assert bar.n == 4
        bar.update(4, steps_per_s=123456.0, mean_return=-1.25, mean_level=2.5)
        bar.update(5, steps_per_s=2.0e6, mean_return=3.0, mean_level=2.75)
        assert bar.n == 6
        bar.write("checkpoint saved")
    text = out.getvalue()
    assert "6/10" in text
    assert "sps=2M" in text and "ret=3" in text and "lvl=2.75" in text
    assert "checkpoint saved" in text
    disabled = ProgressBar(3, disable=True, file=io.StringIO())
    disabled.update(0, 1.0, 0.0, 0.0)
    assert disabled.n == 1
    disabled.close()
