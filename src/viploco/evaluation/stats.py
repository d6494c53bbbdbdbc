"""Confidence intervals for evaluation results (pure numpy/scipy, no JAX).

An evaluation cell holds ``n`` episodes: its success rate is a binomial count ``k / n`` and
its return a sample mean. Which intervals, and why:

* **success rate**: the Wilson score interval. At the paper's n = 20 the normal
  ("Wald") interval collapses to a point at 0 or 20 successes and undercovers near them;
  Wilson stays inside [0, 1] and keeps close to its nominal coverage there.
* **difference of two success rates** (method A - method B, independent episodes):
  Newcombe's hybrid score interval (method 10 of Newcombe, Stat. Med. 1998), built from the
  two Wilson intervals; it inherits their behaviour at 0 % and 100 %.
* **difference of two mean returns**: Welch's t interval (unequal variances) from each
  cell's mean, standard deviation and episode count.

Results rows store ``std_return`` as the population standard deviation (``numpy.std``,
ddof 0); :func:`sample_std` converts it. All intervals are two-sided at ``level``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy import stats as _st


class Interval(NamedTuple):
    """An estimate and its two-sided confidence interval [low, high]."""

    estimate: float
    low: float
    high: float

    def excludes_zero(self) -> bool:
        """True when the whole interval lies on one side of 0 (a detectable difference)."""
        return self.low > 0.0 or self.high < 0.0


def z_value(level: float = 0.95) -> float:
    """Two-sided standard-normal quantile: 1.959964 for ``level`` 0.95."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"confidence level must be in (0, 1), got {level}")
    return float(_st.norm.ppf(0.5 + level / 2.0))


def successes(rate: float, episodes: int) -> int:
    """The success count behind a stored rate (``success_rate * episodes``, rounded)."""
    k = round(float(rate) * int(episodes))
    if not 0 <= k <= episodes:
        raise ValueError(f"success rate {rate} is outside [0, 1] for {episodes} episodes")
    return int(k)


def wilson(k: int, n: int, level: float = 0.95) -> Interval:
    """Wilson score interval of a binomial proportion k / n (estimate k / n).

    Bounds: ``(p + z²/2n ± z·sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)``; e.g. 0/20 ->
    [0, 0.161], 10/20 -> [0.299, 0.701] at 95 %.
    """
    if n <= 0:
        raise ValueError(f"need at least one episode for a success interval, got n = {n}")
    if not 0 <= k <= n:
        raise ValueError(f"successes must be in [0, n]: got k = {k}, n = {n}")
    z = z_value(level)
    p, z2 = k / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # clamp the rounding at k = 0 / k = n, where a bound is exactly 0 / 1
    return Interval(p, max(0.0, centre - half), min(1.0, centre + half))


def newcombe_difference(k1: int, n1: int, k2: int, n2: int,
                        level: float = 0.95) -> Interval:
    """Interval for p1 - p2 of two independent proportions (Newcombe's hybrid score).

    With Wilson bounds (l1, u1) and (l2, u2): ``d - sqrt((p1-l1)² + (u2-p2)²)`` to
    ``d + sqrt((u1-p1)² + (p2-l2)²)``, d = p1 - p2.
    """
    a, b = wilson(k1, n1, level), wilson(k2, n2, level)
    d = a.estimate - b.estimate
    low = d - math.sqrt((a.estimate - a.low) ** 2 + (b.high - b.estimate) ** 2)
    high = d + math.sqrt((a.high - a.estimate) ** 2 + (b.estimate - b.low) ** 2)
    return Interval(d, low, high)


def sample_std(population_std: float, n: int) -> float:
    """Sample standard deviation (ddof 1) from the population one (ddof 0) of n values."""
    if n < 2:
        return math.nan
    return float(population_std) * math.sqrt(n / (n - 1))


def spread(values: Sequence[float]) -> tuple[float, float, int]:
    """(mean, population std, n) of values, the form :func:`mean_interval` and
    :func:`welch_difference` take (e.g. one value per seed)."""
    v = np.asarray(values, dtype=np.float64)
    return float(v.mean()), float(v.std()), int(v.size)


def mean_interval(mean: float, population_std: float, n: int,
                  level: float = 0.95) -> Interval:
    """Student-t interval of a mean of n values with population std ``population_std``
    (NaN bounds for n < 2)."""
    if n < 2:
        return Interval(float(mean), math.nan, math.nan)
    se = sample_std(population_std, n) / math.sqrt(n)
    t = float(_st.t.ppf(0.5 + level / 2.0, n - 1))
    return Interval(float(mean), mean - t * se, mean + t * se)


def welch_difference(mean1: float, population_std1: float, n1: int,
                     mean2: float, population_std2: float, n2: int,
                     level: float = 0.95) -> Interval:
    """Welch's t interval for mean1 - mean2 (unequal variances; Welch–Satterthwaite
    degrees of freedom). NaN bounds when a side has fewer than 2 values; a zero-width
    interval when both sides have no spread."""
    d = float(mean1) - float(mean2)
    if n1 < 2 or n2 < 2:
        return Interval(d, math.nan, math.nan)
    v1 = sample_std(population_std1, n1) ** 2 / n1
    v2 = sample_std(population_std2, n2) ** 2 / n2
    se2 = v1 + v2
    if se2 == 0.0:
        return Interval(d, d, d)
    dof = se2 * se2 / (v1 * v1 / (n1 - 1) + v2 * v2 / (n2 - 1))
    half = float(_st.t.ppf(0.5 + level / 2.0, dof)) * math.sqrt(se2)
    return Interval(d, d - half, d + half)


def pool_cells(cells: list[tuple[float, float, int]]) -> tuple[float, float, int]:
    """(mean, population std, n) of the union of several cells' episodes, each given as
    (mean, population std, n): the overall mean, and the std from the within- and
    between-cell parts of the variance."""
    n = sum(c[2] for c in cells)
    if n <= 0:
        raise ValueError("pool_cells: no episodes")
    mean = sum(m * k for m, _, k in cells) / n
    var = sum(k * (s * s + (m - mean) ** 2) for m, s, k in cells) / n
    return mean, math.sqrt(max(var, 0.0)), n
