"""NaN/Inf guard."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from viploco.training.guards import NonFiniteError, check_finite, check_order, first_non_finite


def test_finite_metrics_pass():
    check_finite({"loss/total": 1.0, "loss/kl": jnp.float32(0.1), "reward/x": np.ones(3),
                  "env_steps": 10, "robot": "go1"}, iteration=3)


def test_nan_names_the_term_and_iteration():
    metrics = {"loss/value": jnp.float32(0.5), "loss/policy": jnp.float32(np.nan)}
    with pytest.raises(NonFiniteError) as info:
        check_finite(metrics, iteration=17)
    err = info.value
    assert err.term == "loss/policy" and err.iteration == 17 and math.isnan(err.value)
    msg = str(err)
    assert "'loss/policy'" in msg and "iteration 17" in msg
    assert "last good checkpoint is kept" in msg


def test_loss_terms_are_checked_first_in_sorted_order():
    assert check_order(["reward/b", "ppo_loss", "a_metric", "loss/z", "Loss/a"]) == [
        "Loss/a", "loss/z", "ppo_loss", "a_metric", "reward/b"]
    metrics = {"a_grad_norm": np.inf, "loss/z": np.nan, "loss/b": np.array([1.0, -np.inf])}
    assert first_non_finite(metrics) == ("loss/b", -math.inf)
    with pytest.raises(NonFiniteError, match="'loss/b'"):
        check_finite(metrics, 0)
    assert first_non_finite({"a_grad_norm": np.inf, "loss/z": 1.0}) == ("a_grad_norm", math.inf)


def test_skip_and_non_float_values():
    metrics = {"episode/return": float("nan"), "steps": np.int32(5), "flag": True}
    check_finite(metrics, 0, skip={"episode/return"})
    with pytest.raises(NonFiniteError, match="'episode/return'"):
        check_finite(metrics, 0)
    assert isinstance(NonFiniteError("x", 1), FloatingPointError)
