"""Policy-bundle storage: decoders dropped, big kernels int8 per column, exact structure."""

import jax
import jax.numpy as jnp
import numpy as np

from viploco import model as im
from viploco.training.export import (
    EXPORT_DROPPED,
    INT8_MIN_SIZE,
    Int8Weight,
    PolicyBundle,
    compress,
    expand,
)


def _bundle() -> PolicyBundle:
    k = jax.random.split(jax.random.PRNGKey(3), 4)
    big = jax.random.normal(k[0], (256, 128)) * jnp.linspace(0.01, 3.0, 128)  # column scales
    variables = {
        "gru": {"Dense_0": {"kernel": big, "bias": jax.random.normal(k[1], (128,))}},
        "depth_decoder": {"Dense_0": {"kernel": jax.random.normal(k[2], (256, 128))}},
        "proprio_decoder": {"Dense_0": {"kernel": jnp.ones((4, 4))}},
        "mass_raw": jnp.array(0.5),
    }
    ac = {"actor": {"kernel": jax.random.normal(k[3], (8, 4))}, "steps": jnp.array(3)}
    return PolicyBundle(ac_params=ac, model_params=im.InternalModelParams(variables, None, None),
                        normalizer={"mean": jnp.arange(3.0)}, cfg=None)


def test_compress_drops_decoders_and_quantizes_only_big_kernels():
    stored = compress(_bundle())
    v = stored.model_params.variables
    assert not set(EXPORT_DROPPED) & set(v)
    kern = v["gru"]["Dense_0"]["kernel"]
    assert isinstance(kern, Int8Weight) and kern.q.dtype == jnp.int8
    assert kern.scale.shape == (128,) and kern.scale.dtype == jnp.float16
    assert 256 * 128 >= INT8_MIN_SIZE
    assert v["gru"]["Dense_0"]["bias"].dtype == jnp.float16
    assert stored.ac_params["actor"]["kernel"].dtype == jnp.float16  # 32 entries: not int8
    assert stored.ac_params["steps"].dtype == jnp.int32             # ints untouched
    assert stored.normalizer["mean"].dtype == jnp.float32          # normaliser exact


def test_expand_round_trip_error_is_within_half_a_step_per_column():
    b = _bundle()
    back = expand(compress(b))
    w = np.asarray(b.model_params.variables["gru"]["Dense_0"]["kernel"])
    w2 = np.asarray(back.model_params.variables["gru"]["Dense_0"]["kernel"])
    assert w2.dtype == np.float32
    step = np.abs(w).max(axis=0) / 127.0
    # half a quantisation step, plus float16 rounding of the scale (rel. 2^-11 of 127 steps)
    assert np.all(np.abs(w2 - w) <= step * (0.5 + 127 * 2.0**-11) + 1e-7)
    # a column of tiny weights keeps its own resolution (per-column scale)
    assert np.abs(w2[:, 0] - w[:, 0]).max() < 0.01 * np.abs(w[:, 0]).max()
    a = np.asarray(b.ac_params["actor"]["kernel"])
    np.testing.assert_allclose(np.asarray(back.ac_params["actor"]["kernel"]), a, rtol=1e-3,
                               atol=1e-3)
    assert jax.tree.structure(back.ac_params) == jax.tree.structure(b.ac_params)


def test_builtin_go1_bundle_loads_and_is_compact():
    """The shipped default of `viploco-eval --robot go1`: loadable, Go1, format 2, <= 20 MB."""
    from importlib import resources
    from pathlib import Path

    from viploco.training.export import load_policy

    path = Path(str(resources.files("viploco") / "assets" / "go1_policy"))
    size = sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
    assert size <= 20 * 2**20, f"built-in bundle is {size / 2**20:.1f} MiB"
    bundle, trainer = load_policy(path, robot="go1")
    assert trainer.cfg.robot == "go1"
    leaves = jax.tree.leaves(bundle.model_params) + jax.tree.leaves(bundle.ac_params)
    assert leaves and all(np.all(np.isfinite(np.asarray(x))) for x in leaves)
    assert all(x.dtype != jnp.int8 for x in leaves)  # expanded on load
    # the 2026-12-23 H200 bundle: the current model frame and the README's four x options
    model_cfg = trainer.cfg.model
    assert model_cfg.heading_frame is True and model_cfg.networks_read_anchored is False
    assert model_cfg.x_stop_gradient and model_cfg.estimator_zero_init
    assert model_cfg.estimator_nominal_bias and model_cfg.com_loss_normalized
