"""experiments/trace_divergence.py on hand-made traces: the first differing step, the
per-step maximum difference, the terrain check, and its argument errors."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from viploco.evaluation import EpisodeTrace, save_trace
from viploco.terrain.tiles import Terrain

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "trace_divergence.py"
_spec = importlib.util.spec_from_file_location("trace_divergence", SCRIPT)
trace_divergence = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(trace_divergence)


def _terrain(goal_x: float = 5.0) -> Terrain:
    one = lambda *s: np.zeros((1, *s), np.float32)
    return Terrain(box_center=one(3), box_half=one(3) + 1,
                   box_rot=np.eye(3, dtype=np.float32)[None], box_quat=np.asarray([[1, 0, 0, 0]], np.float32), box_active=np.ones(1, bool),
                   box_edge=np.zeros(1, bool), ground_z=np.float32(0.0),
                   terrain_type=np.int32(0), level=np.int32(0), spawn=np.zeros(3, np.float32),
                   goal_x=np.float32(goal_x))


def _save(path: Path, qpos: np.ndarray, terrain: Terrain, success: bool = False) -> Path:
    save_trace(EpisodeTrace(qpos=qpos.astype(np.float32), predicted_com=None, terrain=terrain,
                            dt=0.02, prediction_stride=5, success=success, terminated=True), path)
    return path


def test_divergence_names_the_first_step_and_the_growth(tmp_path):
    base = np.zeros((6, 19))
    other = base.copy()
    other[2, 0] = 0.5          # step 2: base x off by 0.5 m
    other[4, 7] = -2.0         # step 4: a joint off by 2 rad
    a = _save(tmp_path / "a.npz", base, _terrain())
    b = _save(tmp_path / "b.npz", other[:5], _terrain(6.0))   # one step shorter
    r = trace_divergence.divergence(a, b, steps=(0, 2, 4, 5))
    assert r["first_differing_step"] == 2 and r["length"] == [6, 5]
    assert r["max_abs_qpos_difference"] == {"0": 0.0, "2": 0.5, "4": 2.0}  # 5: past b's end
    assert r["same_terrain"] is False and r["identical"] is False
    same = trace_divergence.divergence(a, a)
    assert same["identical"] and same["first_differing_step"] is None and same["same_terrain"]


def test_cli_pairs_output_and_errors(tmp_path, capsys):
    a = _save(tmp_path / "a.npz", np.zeros((3, 19)), _terrain())
    out = tmp_path / "d.json"
    trace_divergence.main([str(a), str(a), "--steps", "1", "--out", str(out)])
    assert "identical" in capsys.readouterr().out
    assert json.loads(out.read_text())["pairs"][0]["identical"] is True
    for argv, message in (([str(a)], "in pairs"), ([str(a), str(tmp_path / "x.npz")],
                                                   "no such trace"),
                          ([str(a), str(a), "--steps", "x"], "comma-separated")):
        with pytest.raises(SystemExit):
            trace_divergence.main(argv)
        assert message in capsys.readouterr().err
