"""A blind internal model (``use_depth`` False, PIP-Loco's setting): no depth networks, the
image is ignored, and the loss trains without it."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from conftest import CFG, DIMS, FAST_COMPILE, toy_batch

from viploco.model import embed, init_params, make_optimizer, model_loss, train_step

BLIND = dataclasses.replace(CFG, use_depth=False)
BLIND_DIMS = dataclasses.replace(DIMS, depth_hw=(0, 0))


def test_blind_model_has_no_depth_networks_and_ignores_the_image():
    params = init_params(jax.random.PRNGKey(0), BLIND, BLIND_DIMS)
    assert not {"depth_encoder", "depth_decoder"} & set(params.variables)
    seeing = init_params(jax.random.PRNGKey(0), CFG, DIMS)
    assert {"depth_encoder", "depth_decoder"} <= set(seeing.variables)
    proprio = jnp.ones((2, DIMS.proprio))
    e0 = embed(params, proprio, jnp.zeros((2, 16, 16)))
    e1 = embed(params, proprio, jnp.ones((2, 16, 16)))
    np.testing.assert_array_equal(np.asarray(e0), np.asarray(e1))
    assert e0.shape == (2, CFG.enc_units)          # the proprio encoder's output alone


def test_blind_model_trains_without_an_image():
    params = init_params(jax.random.PRNGKey(1), BLIND, BLIND_DIMS)
    batch = toy_batch(jax.random.PRNGKey(42))
    batch = batch.replace(depth=batch.depth[..., :0, :0])          # (T, B, 0, 0)
    cfg = dataclasses.replace(BLIND, lr=1e-3)
    opt = make_optimizer(cfg).init(params)
    loss = jax.jit(lambda p, k: model_loss(p, batch, k, cfg)[0], compiler_options=FAST_COMPILE)
    step = jax.jit(lambda p, o, k: train_step(p, o, batch, k, cfg), compiler_options=FAST_COMPILE)
    key = jax.random.PRNGKey(0)
    before = float(loss(params, key))
    for i in range(8):
        params, opt, met = step(params, opt, jax.random.PRNGKey(i))
    assert float(met["model/recon_depth"]) == 0.0
    assert np.isfinite(before) and float(loss(params, key)) < before
