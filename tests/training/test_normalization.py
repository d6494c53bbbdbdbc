"""RunningStats: parallel Welford update against numpy, normalisation, jit."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.training import normalization
from viploco.training.normalization import RunningStats, normalize, update

update_jit = jax.jit(update)


def test_matches_numpy_over_several_updates():
    rng = np.random.default_rng(0)
    batches = [rng.normal(loc=3.0, scale=2.0, size=(n, 4)).astype(np.float32) for n in (5, 1, 17)]
    batches += [rng.normal(loc=-1.0, scale=0.1, size=(9, 4)).astype(np.float32)]
    stats = RunningStats.init(4)
    seen = []
    for b in batches:
        stats = update(stats, jnp.asarray(b))
        seen.append(b)
        all_x = np.concatenate(seen)
        np.testing.assert_allclose(np.asarray(stats.mean), all_x.mean(0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(np.asarray(stats.var), all_x.var(0), rtol=1e-4, atol=1e-6)
        assert float(stats.count) == len(all_x)


def test_first_update_is_exact_batch_statistics():
    x = jnp.array([[1.0, 10.0], [3.0, 10.0]])
    stats = update(normalization.init((2,)), x)
    np.testing.assert_allclose(np.asarray(stats.mean), [2.0, 10.0])
    np.testing.assert_allclose(np.asarray(stats.var), [1.0, 0.0])


def test_time_major_batch_and_jit():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(3, 6, 2, 2)).astype(np.float32)  # (T, B, 2, 2) features (2, 2)
    stats = update_jit(RunningStats.init((2, 2)), jnp.asarray(x))
    stats = update_jit(stats, jnp.asarray(x[0] * 2.0 + 1.0)[None])
    all_x = np.concatenate([x.reshape(-1, 2, 2), x[0] * 2.0 + 1.0])
    np.testing.assert_allclose(np.asarray(stats.mean), all_x.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(stats.var), all_x.var(0), rtol=1e-4, atol=1e-6)
    assert update_jit._cache_size() == 2  # (3, 6, ...) and (1, 6, ...) batches


def test_normalize_formula_and_clip():
    stats = RunningStats(mean=jnp.array([1.0, 0.0]), var=jnp.array([4.0, 0.0]),
                         count=jnp.float32(10))
    x = jnp.array([[3.0, 0.0], [101.0, 0.001]])
    z = np.asarray(normalize(stats, x))
    np.testing.assert_allclose(z[0], [2.0 / 2.01, 0.0], rtol=1e-6)
    np.testing.assert_allclose(z[1], [5.0, 0.1], rtol=1e-5)  # clipped; constant feature finite
    np.testing.assert_allclose(np.asarray(normalize(stats, x, clip=1.0))[1, 0], 1.0)
    # Fresh stats (mean 0, var 1) are nearly the identity.
    fresh = np.asarray(normalize(RunningStats.init(2), x[:1]))
    np.testing.assert_allclose(fresh, np.asarray(x[:1]) / 1.01, rtol=1e-6)


def test_shape_error():
    with pytest.raises(ValueError, match="feature shape"):
        update(RunningStats.init(4), jnp.zeros((5, 3)))
    with pytest.raises(ValueError, match="feature shape"):
        update(RunningStats.init(4), jnp.zeros((4,)))
