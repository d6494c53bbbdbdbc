"""experiments/bench/eval_repeat.py on hand-made result folders: identical cells are counted
only when both numbers are equal to the last bit, differences and pooled rates by hand."""

import importlib.util
import json
from pathlib import Path

import pytest

from viploco.evaluation.evaluate import RESULTS_FORMAT

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "bench" / "eval_repeat.py"
_spec = importlib.util.spec_from_file_location("eval_repeat", SCRIPT)
rep = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rep)


def _run(path: Path, cells):
    path.mkdir()
    rows = [{"robot": "go1", "terrain": t, "level": lv, "success_rate": s, "mean_return": r}
            for t, lv, s, r in cells]
    (path / "results.json").write_text(json.dumps({"format": RESULTS_FORMAT, "rows": rows}))
    return path


def test_pairs_by_hand(tmp_path):
    a = _run(tmp_path / "a", [("slope", 5, 0.95, 32.84), ("tilt", 8, 0.20, 12.85)])
    b = _run(tmp_path / "b", [("slope", 5, 0.95, 32.84), ("tilt", 8, 0.20, 12.74),
                              ("gap", 9, 0.0, 5.9)])  # gap 9: not in a, not compared
    c = _run(tmp_path / "c", [("slope", 5, 0.80, 30.84), ("tilt", 8, 0.20, 12.85)])
    rows = rep.main([str(a), str(b), str(c), "--out", str(tmp_path / "o.json")])
    ab, ac, bc = rows
    assert (ab["cells"], ab["identical_cells"]) == (2, 1)  # tilt: same success, return differs
    assert ab["max_abs_d_success"] == 0.0
    assert ab["max_abs_d_return"] == pytest.approx(0.11)
    assert (ac["identical_cells"], ac["max_abs_d_success"]) == (1, pytest.approx(0.15))
    assert ac["success_a"] == pytest.approx(0.575) and ac["success_b"] == pytest.approx(0.5)
    assert bc["identical_cells"] == 0
    assert json.loads((tmp_path / "o.json").read_text())["rows"] == rows


def test_no_shared_cell_and_one_run_are_errors(tmp_path):
    a = _run(tmp_path / "a", [("slope", 5, 1.0, 30.0)])
    b = _run(tmp_path / "b", [("slope", 6, 1.0, 30.0)])
    with pytest.raises(ValueError, match="share no"):
        rep.compare(a, b)
    with pytest.raises(SystemExit):
        rep.parse_args([str(a)])
