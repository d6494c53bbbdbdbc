"""NaN/Inf guard: stop training at the first non-finite loss term, before it is saved.

Use at every chunk boundary, *before* checkpointing::

    metrics = jax.device_get(metrics)
    check_finite(metrics, iteration)      # raises NonFiniteError
    ckpt.save(iteration + 1, state, ...)
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

import jax
import numpy as np


class NonFiniteError(FloatingPointError):
    """A metric (normally a loss term) became NaN or infinite."""

    def __init__(self, term: str, iteration: int, value: float = float("nan")) -> None:
        self.term = term
        self.iteration = iteration
        self.value = value
        super().__init__(
            f"Non-finite value ({value}) in '{term}' at iteration {iteration}. Training "
            "stopped before saving this iteration, so the last good checkpoint is kept. "
            "Fix: look at what feeds this term (learning rate, reward/observation scales, "
            "loss weights), then resume with --resume from that checkpoint."
        )


def check_order(names: Collection[str]) -> list[str]:
    """Deterministic check order: names containing ``loss`` (sorted), then the rest
    (sorted)."""
    losses = sorted(n for n in names if "loss" in n.lower())
    others = sorted(n for n in names if "loss" not in n.lower())
    return losses + others


def first_non_finite(metrics: Mapping[str, Any],
                     skip: Collection[str] = ()) -> tuple[str, float] | None:
    """``(name, first bad value)`` of the first metric (in ``check_order``) holding a NaN or
    infinity, or ``None``. Non-numeric values and names in ``skip`` are ignored."""
    host = jax.device_get({k: v for k, v in metrics.items() if k not in skip})
    for name in check_order(host):
        arr = np.asarray(host[name])
        if not np.issubdtype(arr.dtype, np.inexact):
            continue
        finite = np.isfinite(arr)
        if not finite.all():
            return name, float(np.real(arr[~finite].flat[0]))
    return None


def check_finite(metrics: Mapping[str, Any], iteration: int,
                 skip: Collection[str] = ()) -> None:
    """Raise ``NonFiniteError`` for the first non-finite metric, loss terms first.

    Every float metric is checked (arrays element-wise). Put metrics that may be NaN by
    design (e.g. a mean over finished episodes when none finished) in ``skip``.
    """
    bad = first_non_finite(metrics, skip)
    if bad is not None:
        name, value = bad
        raise NonFiniteError(name, int(iteration), value)
