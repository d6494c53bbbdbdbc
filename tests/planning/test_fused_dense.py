"""The fused dense kernel (viploco.planning.fused_dense) against its XLA reference form.

The kernel runs interpreted on the CPU (``use_pallas=True``): the same program a GPU
compiles, minus Triton's own code generation, so these tests pin its indexing, masking and
arithmetic. Sizes are chosen so that no dimension is a multiple of a block: rows (37) and
columns (70) leave partial blocks, every width leaves a partial K chunk.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.planning import fused_dense as fd
from viploco.planning.fused_dense import Prologue, Segment, fused_dense

B, D, N = 37, 48, 70


def _case():
    k = jax.random.split(jax.random.PRNGKey(0), 10)
    parts = jax.random.normal(k[0], (B, 3 * D))
    h = jnp.tanh(jax.random.normal(k[1], (B, D)))
    wide = 3.0 * jax.random.normal(k[2], (B, 80))
    xs = 4.0 * jax.random.normal(k[3], (B, 20))
    keep = (jnp.arange(20) % 3 != 0).astype(jnp.float32)
    segments = (Segment(Prologue.GRU, D), Segment(Prologue.LN_SILU, 40, offset=30),
                Segment(Prologue.SYMLOG, 20), Segment(Prologue.RAW, 50, offset=10))
    inputs = (parts, h, jax.random.normal(k[4], (3 * D,)), jax.random.normal(k[5], (3 * D,)),
              wide, jax.random.normal(k[6], (40,)), jax.random.normal(k[7], (40,)),
              xs, keep, wide)
    w = jax.random.normal(k[8], (D + 40 + 20 + 50, N)) / 10.0
    return segments, inputs, w, jax.random.normal(k[9], (N,))


def test_reference_form_is_the_model_arithmetic():
    """Hand-built: each prologue as the model's layers compute it (flax LayerNorm, the GRU
    cell of viploco.model.networks), concatenated, times W, plus bias."""
    import flax.linen as nn

    segments, inputs, w, bias = _case()
    parts, h, gs, gb, wide, ls, lb, xs, keep, _ = inputs
    ln = nn.LayerNorm().apply({"params": {"scale": ls, "bias": lb}}, wide[:, 30:70])
    # the GRU cell after its product (LayerNormGRU), from the raw gates `parts`
    gates = nn.LayerNorm().apply({"params": {"scale": gs, "bias": gb}}, parts)
    r, c, u = jnp.split(gates, 3, axis=-1)
    r = jax.nn.sigmoid(r)
    h_new = jax.nn.sigmoid(u - 1.0) * jnp.tanh(r * c) + (1.0 - jax.nn.sigmoid(u - 1.0)) * h
    sym = jnp.where(keep > 0.5, jnp.sign(xs) * jnp.log1p(jnp.abs(xs)), 0.0)
    x = jnp.concatenate([h_new, jax.nn.silu(ln), sym, wide[:, 10:60]], axis=-1)
    out, hn = fused_dense(segments, inputs, w, bias, use_pallas=False)
    np.testing.assert_allclose(hn, h_new, atol=2e-6)
    np.testing.assert_allclose(out, x @ w + bias, atol=2e-5)


@pytest.mark.parametrize("prefetch", [True, False], ids=["prefetch", "in_trip"])
def test_interpreted_kernel_equals_reference(monkeypatch, prefetch):
    """Both load schedules of the K loops (``PREFETCH``: one trip ahead, or in the trip that
    uses them) compute the same layer."""
    monkeypatch.setattr(fd, "PREFETCH", prefetch)
    segments, inputs, w, bias = _case()
    ref, h_ref = fused_dense(segments, inputs, w, bias, use_pallas=False)
    out, h_new = fused_dense(segments, inputs, w, bias, use_pallas=True)
    assert out.shape == (B, N) and h_new.shape == (B, D)
    assert np.isfinite(np.asarray(out)).all()
    np.testing.assert_allclose(out, ref, atol=1e-5)
    np.testing.assert_allclose(h_new, h_ref, atol=1e-6)


def test_default_is_reference_on_cpu_and_kernel_when_forced(monkeypatch):
    segments, inputs, w, bias = _case()
    ref, _ = fused_dense(segments, inputs, w, bias, use_pallas=False)
    out, _ = jax.jit(lambda i, w, b: fused_dense(segments, i, w, b))(inputs, w, bias)
    np.testing.assert_allclose(out, ref, atol=1e-5)
    monkeypatch.setattr(fd, "DEFAULT_USE_PALLAS", True)
    out2, _ = fused_dense(segments[1:2], inputs[4:7], w[D:D + 40])
    ref2, _ = fused_dense(segments[1:2], inputs[4:7], w[D:D + 40], use_pallas=False)
    np.testing.assert_allclose(out2, ref2, atol=1e-5)


def test_bad_shapes_name_the_problem():
    segments, inputs, w, bias = _case()
    with pytest.raises(ValueError, match="W has shape"):
        fused_dense(segments, inputs, w[:-1], bias)
    with pytest.raises(ValueError, match="reads 70 columns"):
        fused_dense((Segment(Prologue.LN_SILU, 40, offset=30),),
                    (inputs[4][:, :60], inputs[5], inputs[6]), w[:40])
    with pytest.raises(ValueError, match="input arrays"):
        fused_dense(segments, inputs[:-1], w, bias)


def test_gpu_lowering_builds_the_triton_kernel():
    """The kernel lowers for a CUDA GPU on this CPU machine (Pallas' Triton lowering runs at
    lowering time; Triton's compilation itself needs the GPU)."""
    segments, inputs, w, bias = _case()
    f = jax.jit(lambda i, w, b: fd._fused_dense_pallas(segments, i, w, b))
    text = f.trace(inputs, w, bias).lower(lowering_platforms=("cuda",)).as_text()
    assert "triton" in text


def test_bf16_operands_round_only(monkeypatch):
    """``DOT_BF16``: the same layer with bfloat16-rounded operands (8 mantissa bits: errors
    of ~1e-2 relative at these sums, not of the size of the values)."""
    monkeypatch.setattr(fd, "DOT_BF16", True)
    segments, inputs, w, bias = _case()
    ref, h_ref = fused_dense(segments, inputs, w, bias, use_pallas=False)
    out, h_new = fused_dense(segments, inputs, w, bias, use_pallas=True)
    err = float(jnp.max(jnp.abs(out - ref)))
    assert 0.0 < err < 2e-2 * float(jnp.max(jnp.abs(ref)))
    np.testing.assert_allclose(h_new, h_ref, atol=1e-6)     # h' is computed before the product


def test_tiling_names_parse_to_module_settings():
    assert fd.tiling_settings("16x64x128w2") == {"BLOCK_M": 16, "BLOCK_N": 64, "BLOCK_K": 128,
                                                 "NUM_WARPS": 2}
    assert fd.tiling_settings("64x64x32w4s3u1") == {
        "BLOCK_M": 64, "BLOCK_N": 64, "BLOCK_K": 32, "NUM_WARPS": 4, "NUM_STAGES": 3,
        "UNROLL": True}
    with pytest.raises(ValueError, match="e.g. 16x64x64w4"):
        fd.tiling_settings("16x64")


def test_settings_apply_inside_the_block_and_are_restored():
    before = (fd.BLOCK_M, fd.PREFETCH)
    with fd.settings({"BLOCK_M": 16, "PREFETCH": not before[1]}):
        assert (fd.BLOCK_M, fd.PREFETCH) == (16, not before[1])
    assert (fd.BLOCK_M, fd.PREFETCH) == before
    with pytest.raises(ValueError, match="unknown setting.*BLOCKM"):
        with fd.settings({"BLOCKM": 16}):
            pass
    assert fd.BLOCK_M == before[0]
