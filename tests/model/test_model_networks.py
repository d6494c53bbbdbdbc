"""The depth decoder's transposed convolutions in their stride-1 (sub-pixel) form."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.model.networks import (
    DepthDecoder,
    SubpixelConvTranspose,
    _subpixel_taps,
    subpixel_conv_transpose,
)


def _dilated(x, w, stride):
    return jax.lax.conv_transpose(x, w, (stride, stride), "SAME",
                                  dimension_numbers=("NHWC", "HWIO", "NHWC"))


def test_taps_of_the_decoders_kernel_by_hand() -> None:
    """Kernel 4, stride 2, 'SAME' pads the dilated input by 2, so (hand-derived)
    y[2i] = W0 x[i-1] + W2 x[i] and y[2i+1] = W1 x[i] + W3 x[i+1]."""
    phases, lo, hi = _subpixel_taps(4, 2)
    assert phases == [[(0, -1), (2, 0)], [(1, 0), (3, 1)]]
    assert (lo, hi) == (-1, 1)


@pytest.mark.parametrize(("kernel", "stride"), [(4, 2), (3, 2), (5, 2), (4, 3)])
def test_values_and_gradients_equal_the_dilated_form(kernel: int, stride: int) -> None:
    kx, kw, kc = jax.random.split(jax.random.PRNGKey(0), 3)
    x = jax.random.normal(kx, (2, 5, 4, 3))
    w = jax.random.normal(kw, (kernel, kernel, 3, 2))
    ref = _dilated(x, w, stride)
    out = subpixel_conv_transpose(x, w, stride)
    assert out.shape == ref.shape == (2, 5 * stride, 4 * stride, 2)
    np.testing.assert_allclose(out, ref, rtol=1e-5, atol=1e-5)
    cot = jax.random.normal(kc, ref.shape)  # a loss <cot, y> reaches every output pixel
    g_ref = jax.grad(lambda x, w: jnp.sum(cot * _dilated(x, w, stride)), (0, 1))(x, w)
    g_out = jax.grad(lambda x, w: jnp.sum(cot * subpixel_conv_transpose(x, w, stride)),
                     (0, 1))(x, w)
    for a, b in zip(g_out, g_ref):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_module_has_nn_conv_transposes_parameters_and_output() -> None:
    """Same parameter names, shapes and initial values as nn.ConvTranspose, same output on
    its parameters: bundles saved with the old decoder load and decode the same."""
    x = jax.random.normal(jax.random.PRNGKey(1), (2, 4, 4, 3))
    old = nn.ConvTranspose(5, (4, 4), strides=(2, 2), padding="SAME")
    new = SubpixelConvTranspose(5, 4, 2)
    p_old, p_new = old.init(jax.random.PRNGKey(2), x), new.init(jax.random.PRNGKey(2), x)
    assert jax.tree.structure(p_old) == jax.tree.structure(p_new)
    for a, b in zip(jax.tree.leaves(p_old), jax.tree.leaves(p_new)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(new.apply(p_old, x), old.apply(p_old, x), rtol=1e-5, atol=1e-5)


def test_decoder_keeps_the_conv_transpose_parameter_names() -> None:
    dec = DepthDecoder(depth=2, kernel=4, stages=3, min_res=4)
    params = dec.init(jax.random.PRNGKey(0), jnp.zeros((1, 7)))["params"]
    assert {k for k in params if k.startswith("ConvTranspose")} == {
        "ConvTranspose_0", "ConvTranspose_1", "ConvTranspose_2"}
    assert "bias" in params["ConvTranspose_2"] and "bias" not in params["ConvTranspose_0"]
    assert dec.apply({"params": params}, jnp.ones((2, 7))).shape == (2, 32, 32)
