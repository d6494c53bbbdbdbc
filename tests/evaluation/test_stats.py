"""Confidence intervals of evaluation results, against hand-derived and published values."""

import math

import numpy as np
import pytest

from viploco.evaluation import stats


def test_wilson_hand_values():
    # 0/20: upper bound z^2 / (n + z^2) = 3.8415 / 23.8415
    z2 = stats.z_value(0.95) ** 2
    assert stats.z_value(0.95) == pytest.approx(1.959964, abs=1e-6)
    ci = stats.wilson(0, 20)
    assert (ci.estimate, ci.low) == (0.0, 0.0)
    assert ci.high == pytest.approx(z2 / (20 + z2), abs=1e-12)
    assert ci.high == pytest.approx(0.16113, abs=1e-5)
    # 10/20: centre 1/2, half-width z/(1+z^2/n) * sqrt(1/80 + z^2/1600)
    ci = stats.wilson(10, 20)
    half = 1.959964 / (1 + z2 / 20) * math.sqrt(0.25 / 20 + z2 / 1600)
    assert (ci.low, ci.high) == (pytest.approx(0.5 - half, abs=1e-6),
                                 pytest.approx(0.5 + half, abs=1e-6))
    assert (ci.low, ci.high) == (pytest.approx(0.29930, abs=1e-5), pytest.approx(0.70070, abs=1e-5))
    # symmetry k <-> n - k
    a, b = stats.wilson(3, 20), stats.wilson(17, 20)
    assert a.low == pytest.approx(1 - b.high) and a.high == pytest.approx(1 - b.low)
    assert stats.wilson(20, 20).high == 1.0


def test_newcombe_difference_matches_the_published_examples():
    # Newcombe (1998), Table II, method 10 (hybrid score): 56/70 - 48/80 -> 0.0524 to 0.3339;
    # 9/10 - 3/10 -> 0.1705 to 0.8090
    ci = stats.newcombe_difference(56, 70, 48, 80)
    assert ci.estimate == pytest.approx(0.2)
    assert (ci.low, ci.high) == (pytest.approx(0.0524, abs=1e-4), pytest.approx(0.3339, abs=1e-4))
    ci = stats.newcombe_difference(9, 10, 3, 10)
    assert (ci.low, ci.high) == (pytest.approx(0.1705, abs=1e-4), pytest.approx(0.8090, abs=1e-4))
    # antisymmetric in the two arms; equal arms -> an interval around 0
    back = stats.newcombe_difference(48, 80, 56, 70)
    assert (back.low, back.high) == (pytest.approx(-0.3339, abs=1e-4),
                                     pytest.approx(-0.0524, abs=1e-4))
    same = stats.newcombe_difference(0, 20, 0, 20)
    assert same.estimate == 0.0 and same.low < 0 < same.high and not same.excludes_zero()


def test_welch_difference_matches_a_direct_computation():
    rng = np.random.default_rng(0)
    a, b = rng.normal(10.0, 2.0, 20), rng.normal(8.0, 3.0, 25)
    ci = stats.welch_difference(a.mean(), a.std(), a.size, b.mean(), b.std(), b.size)
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    dof = (va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
    from scipy import stats as st
    half = st.t.ppf(0.975, dof) * math.sqrt(va + vb)
    assert ci.estimate == pytest.approx(a.mean() - b.mean())
    assert (ci.low, ci.high) == (pytest.approx(ci.estimate - half), pytest.approx(ci.estimate + half))
    # hand case: equal std 2 (population) over n = 20 each -> se = 2 sqrt(20/19) sqrt(2/20)
    ci = stats.welch_difference(1.0, 2.0, 20, 0.0, 2.0, 20)
    se = 2.0 * math.sqrt(20 / 19) * math.sqrt(2 / 20)
    assert ci.high - ci.estimate == pytest.approx(st.t.ppf(0.975, 38) * se)
    assert math.isnan(stats.welch_difference(1.0, 0.0, 1, 0.0, 1.0, 20).low)
    assert stats.welch_difference(1.0, 0.0, 5, 0.0, 0.0, 5) == (1.0, 1.0, 1.0)


def test_pool_cells_equals_the_union_of_episodes():
    rng = np.random.default_rng(1)
    parts = [rng.normal(m, s, n) for m, s, n in ((1.0, 1.0, 20), (3.0, 0.5, 10), (-2.0, 2.0, 7))]
    mean, std, n = stats.pool_cells([(p.mean(), p.std(), p.size) for p in parts])
    union = np.concatenate(parts)
    assert (mean, std, n) == (pytest.approx(union.mean()), pytest.approx(union.std()), 37)


def test_bad_inputs_name_the_problem():
    with pytest.raises(ValueError, match="at least one episode"):
        stats.wilson(0, 0)
    with pytest.raises(ValueError, match=r"successes must be in \[0, n\]"):
        stats.wilson(21, 20)
    with pytest.raises(ValueError, match="outside"):
        stats.successes(1.5, 20)
    with pytest.raises(ValueError, match="confidence level"):
        stats.z_value(1.0)
    assert stats.successes(0.35, 20) == 7


def test_spread_is_mean_population_std_and_count():
    # 0.2, 0.4, 0.6: mean 0.4, population variance (0.04 + 0 + 0.04) / 3
    mean, std, n = stats.spread([0.2, 0.4, 0.6])
    assert (mean, n) == (pytest.approx(0.4), 3)
    assert std == pytest.approx(math.sqrt(0.08 / 3))
