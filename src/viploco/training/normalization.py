"""Running mean / variance of observations (parallel Welford, Chan et al. 1979).

``RunningStats`` is a pytree, so it lives inside the trainer's jitted state. ``update`` uses
plain ``jnp`` reductions over the batch axes: with a batch sharded over devices XLA inserts
the cross-device reductions, and the result equals the single-device one.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

Array = jax.Array


@struct.dataclass
class RunningStats:
    """Population mean/variance of all samples seen so far (per feature)."""

    mean: Array
    """(*shape,) running mean."""
    var: Array
    """(*shape,) running population variance (ddof = 0)."""
    count: Array
    """() number of samples seen (float32)."""

    @classmethod
    def init(cls, shape: tuple[int, ...] | int) -> RunningStats:
        """Empty statistics (count 0, mean 0, var 1) for features of ``shape``."""
        shape = (shape,) if isinstance(shape, int) else tuple(shape)
        return cls(
            mean=jnp.zeros(shape, jnp.float32),
            var=jnp.ones(shape, jnp.float32),
            count=jnp.zeros((), jnp.float32),
        )


init = RunningStats.init
"""Module-level alias: ``normalization.init(shape)``."""


def update(stats: RunningStats, x: Array) -> RunningStats:
    """Merge a batch ``x`` of shape (B, ...) or (T, B, ...) (leading dims are samples).

    With ``n`` new samples of mean ``m_b`` and variance ``v_b``, ``N`` old ones and
    ``delta = m_b - mean``: ``mean' = mean + delta * n / (N + n)`` and
    ``var' = (N var + n v_b + delta^2 N n / (N + n)) / (N + n)``. With ``N = 0`` this gives the
    batch statistics exactly.
    """
    feature_ndim = stats.mean.ndim
    if x.ndim <= feature_ndim or x.shape[x.ndim - feature_ndim:] != stats.mean.shape:
        raise ValueError(
            f"RunningStats.update: x has shape {x.shape}, expected (B, ...) + "
            f"{stats.mean.shape} (leading sample axes, then the feature shape)."
        )
    axes = tuple(range(x.ndim - feature_ndim))
    x = x.astype(jnp.float32)
    n = jnp.asarray(x.size // max(stats.mean.size, 1), jnp.float32)
    batch_mean = jnp.mean(x, axis=axes)
    batch_var = jnp.mean(jnp.square(x - batch_mean), axis=axes)
    total = stats.count + n
    delta = batch_mean - stats.mean
    mean = stats.mean + delta * (n / total)
    m2 = stats.var * stats.count + batch_var * n + jnp.square(delta) * (stats.count * n / total)
    return RunningStats(mean=mean, var=m2 / total, count=total)


def normalize(stats: RunningStats, x: Array, clip: float = 5.0, eps: float = 1e-2) -> Array:
    """``clip((x - mean) / (std + eps), -clip, clip)``; ``eps`` keeps constant features finite."""
    z = (x - stats.mean) / (jnp.sqrt(stats.var) + eps)
    return jnp.clip(z, -clip, clip)
