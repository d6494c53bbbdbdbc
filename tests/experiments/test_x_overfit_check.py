"""experiments/x_overfit_check.py: its arms are valid model configs, and its batch is the
linear map its docstring describes (the updates themselves are run by hand)."""

import dataclasses
import importlib.util
from pathlib import Path

import jax
import numpy as np
import pytest

from viploco.model.config import small_model_config

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "x_overfit_check.py"
_spec = importlib.util.spec_from_file_location("x_overfit_check", SCRIPT)
check = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check)


def test_every_arm_is_a_valid_model_config():
    for name, fields in check.ARMS.items():
        cfg = dataclasses.replace(small_model_config(), **fields)
        for k, v in fields.items():
            assert getattr(cfg, k) == v, name


def test_batch_is_the_documented_linear_map():
    batch, dims = check.make_batch(jax.random.PRNGKey(0))
    p, x = np.asarray(batch.proprio), np.asarray(batch.com_state)
    assert x.shape == (check.T, check.B, dims.com) == (16, 8, 36)
    np.testing.assert_allclose(x[..., 2], 0.3 + 0.1 * p[..., 0], rtol=1e-6)
    np.testing.assert_allclose(x[..., 24:36], 3.0 * p[..., 14:26], rtol=1e-6)
    assert np.all(x[..., [0, 1, 4, 5, 6, 7, 8, 9, 10, 11]] == 0.0)


def test_unknown_arm_is_refused():
    with pytest.raises(SystemExit, match="unknown arm"):
        check.main(["--arms", "nope", "--steps", "1"])
