"""experiments/gap_falls.py on hand-made evaluation folders: fall counts from results.json
and the category of each trace's ending from the base position and the floor boxes."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from viploco.evaluation import EpisodeTrace, save_trace, stats
from viploco.evaluation.evaluate import RESULTS_FORMAT
from viploco.terrain.tiles import Terrain

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "gap_falls.py"
_spec = importlib.util.spec_from_file_location("gap_falls", SCRIPT)
gap_falls = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gap_falls)

HALF_WIDTH = 0.75


def _trace(path: Path, level: int, x: float, y: float, *, success: bool = False,
           terminated: bool = True, gap: float = 0.4) -> None:
    """A gap tile with floor segments [-2, 2], [2 + gap, 5], [5 + gap, 8] (top at z = 0), one
    parked slot, and a 2-step base path ending at (x, y)."""
    spans = [(-2.0, 2.0), (2.0 + gap, 5.0), (5.0 + gap, 8.0)] if gap > 0 else [(-2.0, 8.0)]
    centers = [[(a + b) / 2, 0.0, -2.5] for a, b in spans] + [[0.0, 0.0, -100.0]]
    halves = [[(b - a) / 2, HALF_WIDTH, 2.5] for a, b in spans] + [[0.01, 0.01, 0.01]]
    nb = len(centers)
    terrain = Terrain(
        box_center=np.asarray(centers, np.float32), box_half=np.asarray(halves, np.float32),
        box_rot=np.tile(np.eye(3, dtype=np.float32), (nb, 1, 1)),
        box_quat=np.tile(np.asarray([1, 0, 0, 0], np.float32), (nb, 1)),
        box_active=np.asarray([True] * len(spans) + [False]), box_edge=np.zeros(nb, bool),
        ground_z=np.float32(-5.0), terrain_type=np.int32(0), level=np.int32(level),
        spawn=np.zeros(3, np.float32), goal_x=np.float32(5.0 + gap))
    qpos = np.zeros((2, 19), np.float32)
    qpos[-1, :3] = (x, y, 0.1)
    save_trace(EpisodeTrace(qpos=qpos, predicted_com=None, terrain=terrain, dt=0.02,
                            prediction_stride=5, success=success, terminated=terminated), path)


def _eval_dir(folder: Path, fall_rates: dict[int, float], episodes: int = 20) -> Path:
    (folder / "traces").mkdir(parents=True)
    rows = [{"terrain": "gap", "level": lv, "episodes": episodes, "fall_rate": f}
            for lv, f in fall_rates.items()]
    rows.append({"terrain": "slope", "level": 0, "episodes": episodes, "fall_rate": 1.0})
    (folder / "results.json").write_text(json.dumps({"format": RESULTS_FORMAT, "rows": rows}))
    return folder


def test_endings_are_classified_from_the_base_position(tmp_path):
    cases = {  # (level, x, y, flags, gap) -> expected category
        "success": (0, 6.0, 0.0, {"success": True, "terminated": False}, 0.0),
        "timeout": (3, 1.7, 0.1, {"terminated": False}, 0.4),
        "fall beside the corridor": (0, 1.0, HALF_WIDTH + 0.05, {}, 0.0),
        "fall at a gap": (4, 2.2, 0.0, {}, 0.4),          # over the first gap
        "other fall": (4, 0.5, 0.0, {}, 0.4),             # on the spawn floor, far from it
    }
    for kind, (level, x, y, flags, gap) in cases.items():
        path = tmp_path / f"{kind}.npz"
        _trace(path, level, x, y, gap=gap, **flags)
        e = gap_falls.ending(path)
        assert e["kind"] == kind, (kind, e)
        assert e["level"] == level and e["half_width"] == pytest.approx(HALF_WIDTH)
    # the band around a gap: 0.3 m before its near edge, 0.5 m past its far edge
    for x, kind in [(1.69, "other fall"), (1.71, "fall at a gap"), (2.89, "fall at a gap"),
                    (2.91, "other fall"), (5.6, "fall at a gap")]:
        _trace(tmp_path / "b.npz", 5, x, 0.0)
        assert gap_falls.ending(tmp_path / "b.npz")["kind"] == kind, x
    _trace(tmp_path / "e.npz", 2, 6.0, 0.0, gap=0.2)
    assert gap_falls.ending(tmp_path / "e.npz")["gaps"] == [[2.0, pytest.approx(2.2)],
                                                            [5.0, pytest.approx(5.2)]]


def test_fall_rates_are_pooled_over_seeds_and_compared(tmp_path, capsys):
    a = [_eval_dir(tmp_path / f"a{s}", {0: f0, 1: 1.0}) for s, f0 in enumerate((0.25, 0.5))]
    b = [_eval_dir(tmp_path / "b0", {0: 0.75, 1: 0.5, 2: 1.0})]
    _trace(a[0] / "traces" / "trace_gap_L0.npz", 0, 6.0, 0.0, success=True, terminated=False,
           gap=0.0)
    _trace(a[1] / "traces" / "trace_gap_L1.npz", 1, 2.05, 0.0, gap=0.1)
    out = tmp_path / "falls.json"
    gap_falls.main(["A=" + ",".join(map(str, a)), f"B={b[0]}", "--baseline", "B",
                    "--out", str(out)])
    doc = json.loads(out.read_text())
    level0 = doc["fall_rate"]["level 0"]
    assert (level0["A"]["falls"], level0["A"]["episodes"]) == (15, 40)   # 5 + 10 of 2 x 20
    assert (level0["B"]["falls"], level0["B"]["episodes"]) == (15, 20)   # the slope row is not counted
    ci = stats.newcombe_difference(15, 40, 15, 20)
    assert level0["A"]["difference"] == pytest.approx(15 / 40 - 15 / 20)
    assert level0["A"]["ci95"] == [pytest.approx(ci.low), pytest.approx(ci.high)]
    rest = doc["fall_rate"]["levels 1-9"]
    assert (rest["A"]["falls"], rest["A"]["episodes"]) == (40, 40)
    assert (rest["B"]["falls"], rest["B"]["episodes"]) == (30, 40)
    assert doc["endings"]["A"] == {"level 0": {"success": 1}, "levels 1-9": {"fall at a gap": 1}}
    assert doc["endings"]["B"] == {}
    assert "fall rate 15/40 = 0.375, vs B -0.375" in capsys.readouterr().out


def test_bad_arguments_are_named(tmp_path, capsys):
    with pytest.raises(SystemExit):
        gap_falls.main([f"A={tmp_path / 'missing'}"])
    assert "no results.json" in capsys.readouterr().err
    d = _eval_dir(tmp_path / "d", {0: 0.5})
    with pytest.raises(SystemExit):
        gap_falls.main([f"A={d}", "--baseline", "Z"])
    assert "--baseline 'Z' is not one of the arms" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        gap_falls.main([str(d)])
    assert "write LABEL=PATH" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        gap_falls.main([f"A={d}", f"A={d}"])
    assert "two arms are named 'A'" in capsys.readouterr().err


def test_a_level_group_no_arm_evaluated_is_skipped(tmp_path, capsys):
    a = _eval_dir(tmp_path / "a", {0: 0.25})     # as `viploco-eval --levels 0` writes
    b = _eval_dir(tmp_path / "b", {0: 0.5})
    c = _eval_dir(tmp_path / "c", {0: 0.5, 3: 1.0})
    out = tmp_path / "falls.json"
    gap_falls.main([f"A={a}", f"B={b}", "--out", str(out)])
    doc = json.loads(out.read_text(), parse_constant=pytest.fail)   # no NaN written
    assert list(doc["fall_rate"]) == ["level 0"]
    assert "levels 1-9: not evaluated in any arm" in capsys.readouterr().out
    gap_falls.main([f"A={a}", f"C={c}", "--out", str(out)])
    rest = json.loads(out.read_text())["fall_rate"]["levels 1-9"]
    assert rest["A"] == {"falls": 0, "episodes": 0, "fall_rate": None}
    assert (rest["C"]["falls"], rest["C"]["episodes"]) == (20, 20)
    assert "levels 1-9         A: not evaluated" in capsys.readouterr().out


def test_fall_rates_over_seeds_take_each_folder_as_one_sample(tmp_path, capsys):
    a = [_eval_dir(tmp_path / f"a{s}", {0: f}) for s, f in enumerate((0.25, 0.5))]
    b = [_eval_dir(tmp_path / f"b{s}", {0: f}) for s, f in enumerate((0.75, 0.5))]
    out = tmp_path / "falls.json"
    gap_falls.main(["A=" + ",".join(map(str, a)), "B=" + ",".join(map(str, b)),
                    "--baseline", "B", "--out", str(out)])
    row = json.loads(out.read_text())["fall_rate"]["level 0"]["A"]
    assert row["seed_fall_rates"] == [0.25, 0.5]
    # by hand: means 0.375 vs 0.625, sample variances 0.03125 each; se^2 = 0.03125,
    # Welch dof = 2, half-width = t(0.975, 2) * sqrt(0.03125) = 4.303 * 0.1768 = 0.761
    assert row["seed_difference"] == pytest.approx(-0.25)
    assert row["seed_ci95"] == [pytest.approx(-0.25 - 0.7607, abs=1e-3),
                                pytest.approx(-0.25 + 0.7607, abs=1e-3)]
    assert "over seeds (2 vs 2) -0.250" in capsys.readouterr().out
    # one folder in the baseline: no comparison over seeds
    gap_falls.main(["A=" + ",".join(map(str, a)), f"B={b[0]}", "--baseline", "B",
                    "--out", str(out)])
    assert "seed_difference" not in json.loads(out.read_text())["fall_rate"]["level 0"]["A"]


def test_paired_fall_rates_compare_each_policy_with_itself(tmp_path, capsys):
    # the same three policies with (B) and without (A) a setting: level-0 fall rates
    a = [_eval_dir(tmp_path / f"a{s}", {0: f}) for s, f in enumerate((0.35, 0.5, 0.7))]
    b = [_eval_dir(tmp_path / f"b{s}", {0: f}) for s, f in enumerate((0.45, 0.55, 0.8))]
    out = tmp_path / "falls.json"
    gap_falls.main(["A=" + ",".join(map(str, a)), "B=" + ",".join(map(str, b)),
                    "--baseline", "B", "--paired", "--out", str(out)])
    row = json.loads(out.read_text())["fall_rate"]["level 0"]["A"]
    # by hand: differences -0.10, -0.05, -0.10; mean -0.0833, sample std 0.02887,
    # se 0.01667, t(0.975, 2) = 4.303 -> half-width 0.0717: detectable although the
    # unpaired interval over seeds is wide
    assert row["paired"] and row["seed_difference"] == pytest.approx(-0.25 / 3)
    assert row["seed_ci95"] == [pytest.approx(-0.0833 - 0.0717, abs=1e-3),
                                pytest.approx(-0.0833 + 0.0717, abs=1e-3)]
    assert "paired over seeds (3) -0.083" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        gap_falls.main(["A=" + ",".join(map(str, a[:2])), "B=" + ",".join(map(str, b)),
                        "--paired"])
    assert "--paired needs the same number of folders" in capsys.readouterr().err
