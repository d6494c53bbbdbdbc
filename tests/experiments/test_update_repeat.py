"""experiments/bench/update_repeat.py: the leaf comparison is exact and names the leaf."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "bench" / "update_repeat.py"
_spec = importlib.util.spec_from_file_location("update_repeat", SCRIPT)
rep = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rep)


def test_differences_by_hand():
    a = {"gru": {"kernel": np.array([1.0, -4.0], np.float32)}, "out": np.array([2.0, 0.0])}
    same = {"gru": {"kernel": np.array([1.0, -4.0], np.float32)}, "out": np.array([2.0, 0.0])}
    assert rep.differences(a, same) == []
    one_ulp = np.nextafter(np.float32(-4.0), np.float32(0.0))
    b = {"gru": {"kernel": np.array([1.0, one_ulp], np.float32)}, "out": np.array([2.0, 0.5])}
    rows = rep.differences(a, b)
    assert [r["leaf"] for r in rows] == ["['out']", "['gru']['kernel']"]  # largest rel first
    assert rows[0]["max_abs"] == 0.5 and rows[0]["rel"] == 0.25
    assert rows[1]["max_abs"] == pytest.approx(2.0 ** -22) and rows[1]["rel"] == pytest.approx(2.0 ** -24)
    nan = {"gru": {"kernel": np.array([np.nan, -4.0], np.float32)}, "out": np.array([2.0, 0.0])}
    assert rep.differences(nan, nan) == []     # NaN in the same place is no difference
