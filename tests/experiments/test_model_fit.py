"""experiments/model_fit.py on hand-made numbers: the entry groups of x, the table's RMSE /
spread / bias, and the trace mode's pairing of the planner's x_0 with the state at each
model step (the rollout mode needs a policy and is run by hand, see the script)."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from viploco.evaluation import EpisodeTrace, save_trace
from viploco.terrain.tiles import Terrain

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "model_fit.py"
_spec = importlib.util.spec_from_file_location("model_fit", SCRIPT)
model_fit = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(model_fit)


def _terrain() -> Terrain:
    one = lambda *s: np.zeros((1, *s), np.float32)
    return Terrain(box_center=one(3), box_half=one(3) + 1,
                   box_rot=np.eye(3, dtype=np.float32)[None],
                   box_quat=np.asarray([[1, 0, 0, 0]], np.float32), box_active=np.ones(1, bool),
                   box_edge=np.zeros(1, bool), ground_z=np.float32(0.0),
                   terrain_type=np.int32(0), level=np.int32(0), spawn=np.zeros(3, np.float32),
                   goal_x=np.float32(5.0))


def test_groups_cover_every_entry_but_the_anchored_ones_once():
    g = model_fit.groups(36)  # Go1: 12 joints
    idx = sorted(i for _, ids in g for i in ids)
    # x, y (0, 1) and yaw (5) are anchored: never compared
    assert idx == [i for i in range(36) if i not in (0, 1, 5)]
    assert dict(g)["joint vel [rad/s]"] == list(range(24, 36))


def test_table_rmse_spread_and_bias_by_hand():
    target = np.zeros((2, 1, 36))
    target[:, 0, 2] = [0.3, 0.5]          # height: mean 0.4, spread 0.1
    pred = target.copy()
    pred[:, 0, 2] = [0.6, 0.6]            # errors 0.3, 0.1
    rows = {r["entries"]: r for r in model_fit.table(pred, target)}
    z = rows["base height z [m]"]
    assert z["rmse"] == pytest.approx(math.sqrt((0.09 + 0.01) / 2))
    assert z["target_spread"] == pytest.approx(0.1)
    assert z["pred_spread"] == pytest.approx(0.0)
    assert z["bias"] == pytest.approx(0.2)
    assert rows["joint pos [rad]"]["rmse"] == 0.0


def test_trace_mode_pairs_x0_with_the_state_at_each_model_step(tmp_path):
    L, stride, nj = 10, 5, 12
    qpos = np.zeros((L, 7 + nj), np.float32)
    qpos[:, 2] = 0.3
    qpos[:, 3] = 1.0                        # upright: roll = pitch = 0
    qpos[5, 2] = 0.4                        # the second model step stands higher
    pred = np.zeros((L, 9, 12 + 2 * nj), np.float32)
    pred[0, 0, 2] = 0.5                     # x_0 at step 0: 0.2 too high
    pred[5, 0, 2] = 0.4                     # x_0 at step 5: exact
    pred[3, 0, 2] = 9.0                     # a held (stale) entry between ticks: ignored
    pred[5, 0, 12] = 0.1                    # one joint off by 0.1 at step 5
    path = tmp_path / "trace_slope_L0.npz"
    save_trace(EpisodeTrace(qpos=qpos, predicted_com=pred, terrain=_terrain(), dt=0.02,
                            prediction_stride=stride, success=True, terminated=False), path)
    p, a = model_fit.trace_pairs(path)
    assert p.shape == a.shape == (2, 3 + nj)
    np.testing.assert_allclose(a[:, 0], [0.3, 0.4])
    rows = {r["entries"]: r for r in model_fit.trace_table([path])}
    assert rows["base height z [m]"]["rmse"] == pytest.approx(math.sqrt(0.04 / 2), rel=1e-5)
    assert rows["roll, pitch [rad]"]["rmse"] == pytest.approx(0.0, abs=1e-6)
    assert rows["joint pos [rad]"]["rmse"] == pytest.approx(math.sqrt(0.01 / 24), rel=1e-5)
    # k = 1: the prediction made at step 0 for one model step on, against the state at step
    # 5; the one made at step 5 would land at step 10, past the trace's end, so it is dropped
    pred[0, 1, 2] = 0.1
    save_trace(EpisodeTrace(qpos=qpos, predicted_com=pred, terrain=_terrain(), dt=0.02,
                            prediction_stride=stride, success=True, terminated=False), path)
    p1, a1 = model_fit.trace_pairs(path, k=1)
    assert p1.shape == (1, 3 + nj)
    np.testing.assert_allclose([p1[0, 0], a1[0, 0]], [0.1, 0.4])
    rows1 = model_fit.trace_table([path], k=1)
    assert {r["k"] for r in rows1} == {1}
    assert rows1[0]["rmse"] == pytest.approx(0.3, rel=1e-5)
    with pytest.raises(ValueError, match="outside"):
        model_fit.trace_pairs(path, k=9)


def test_trace_mode_refuses_a_trace_without_predictions(tmp_path):
    path = tmp_path / "trace_slope_L0.npz"
    save_trace(EpisodeTrace(qpos=np.zeros((3, 19), np.float32), predicted_com=None,
                            terrain=_terrain(), dt=0.02, prediction_stride=5, success=False,
                            terminated=True), path)
    with pytest.raises(ValueError, match="--planner mppi"):
        model_fit.trace_pairs(path)


def test_plot_draws_labelled_fits_and_refuses_unlabelled_ones(tmp_path):
    rows = [{"entries": "base height z [m]", "rmse": 0.2, "target_spread": 0.1,
             "pred_spread": 0.1, "bias": 0.0}]
    a = tmp_path / "a.json"
    a.write_text(__import__("json").dumps({"rows": rows}))
    b = tmp_path / "b.json"
    b.write_text(__import__("json").dumps({"arms": {"loaded weights": rows}}))
    out = tmp_path / "fit.png"
    assert model_fit.main(["--plot", str(out), f"a={a}", f"b={b}"]) == 0
    assert out.stat().st_size > 1000
    with pytest.raises(SystemExit, match="label=path"):
        model_fit.main(["--plot", str(out), str(a)])
