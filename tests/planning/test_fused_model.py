"""The fused planner step (viploco.planning.fused_model) equals the model's own step.

The model's random init leaves some output layers at zero (reward, rigid-body force), so the
weights are perturbed first: every part of the step then moves the compared numbers."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco import model as im
from viploco.model.config import ModelDims
from viploco.planning import fused_dense as fd
from viploco.planning.fused_model import fused_planner, fused_step, pack
from viploco.planning.model_adapter import internal_model_planner
from viploco.planning.mppi import MPPIConfig, init_plan_state, plan

DIMS = ModelDims(proprio=9, action=5, joints=4, depth_hw=(16, 16))
CFG = im.InternalModelConfig(deter=48, hidden=40, stoch=4, classes=8, head_units=56,
                             enc_units=16, cnn_depth=4)
B = 11


def _params(cfg: im.InternalModelConfig) -> im.InternalModelParams:
    p = im.init_params(jax.random.PRNGKey(0), cfg, DIMS)
    leaves, tree = jax.tree.flatten(p.variables)
    keys = jax.random.split(jax.random.PRNGKey(1), len(leaves))
    leaves = [a + 0.2 * jax.random.normal(k, a.shape) for a, k in zip(leaves, keys, strict=True)]
    return dataclasses.replace(p, variables=jax.tree.unflatten(tree, leaves))


def _state(cfg: im.InternalModelConfig, batch: int, seed: int = 2):
    k = jax.random.split(jax.random.PRNGKey(seed), 4)
    z = jax.nn.one_hot(jax.random.randint(k[1], (batch, cfg.stoch), 0, cfg.classes),
                       cfg.classes).reshape(batch, -1)
    y = im.ModelState(h=jnp.tanh(jax.random.normal(k[0], (batch, cfg.deter))), z=z,
                      x=jax.random.normal(k[2], (batch, DIMS.com)))
    return y, jax.random.normal(k[3], (batch, DIMS.action))


@pytest.mark.parametrize("use_pallas", [False, True], ids=["xla", "kernel"])
@pytest.mark.parametrize("cfg", [CFG, dataclasses.replace(CFG, head_layers=1,
                                                          networks_read_anchored=True)],
                         ids=["default", "one_layer_heads"])
def test_fused_step_equals_model_step(monkeypatch, use_pallas, cfg):
    monkeypatch.setattr(fd, "DEFAULT_USE_PALLAS", use_pallas)
    params = _params(cfg)
    y, a = _state(cfg, B)
    g = im.prior_noise(params, jax.random.PRNGKey(3), (B,))
    ref = im.imagine_step_from_noise(params, y, a, g)
    r_ref = im.reward(params, y, a).mean()
    # a new function object: DEFAULT_USE_PALLAS is read at trace time, not in jit's cache key
    h, z, x, r = jax.jit(lambda *args: fused_step(*args))(pack(params), y.h, y.z, y.x, a, g)
    np.testing.assert_allclose(h, ref.h, atol=2e-5)
    np.testing.assert_allclose(z, ref.z, atol=1e-6)       # the same latent sample
    np.testing.assert_allclose(x, ref.x, atol=2e-5)
    np.testing.assert_allclose(r, r_ref, atol=2e-5)
    assert float(jnp.std(r)) > 1e-3 and float(jnp.std(x - y.x)) > 1e-3   # the test can fail


def test_nested_vmap_merges_into_one_batch():
    params = _params(CFG)
    fw = pack(params)
    y, a = _state(CFG, 6)
    g = im.prior_noise(params, jax.random.PRNGKey(3), (6,))
    flat = fused_step(fw, y.h, y.z, y.x, a, g)

    def one(h, z, x, a, g):
        out = fused_step(fw, h[None], z[None], x[None], a[None], g[None])
        return tuple(o[0] for o in out)

    grid = [arr.reshape((2, 3) + arr.shape[1:]) for arr in (y.h, y.z, y.x, a, g)]
    nested = jax.jit(jax.vmap(jax.vmap(one)))(*grid)
    for u, v in zip(nested, flat, strict=True):
        np.testing.assert_allclose(u.reshape(v.shape), v, atol=1e-6)
    with pytest.raises(NotImplementedError, match="weights"):
        jax.vmap(lambda w: fused_step(w, y.h, y.z, y.x, a, g))(
            jax.tree.map(lambda l: jnp.stack([l, l]), fw))


@pytest.mark.parametrize("after", [False, True], ids=["in_chain", "score_after_rollout"])
def test_plan_with_the_fused_model_equals_the_models_plan(after):
    """The whole plan (prepare once, step_reward in the candidate rollouts; with
    ``score_after_rollout`` the step and the base reward on the prepared weights)."""
    params = _params(CFG)
    base = internal_model_planner(0.99, 5)
    cfg = MPPIConfig(horizon=3, iterations=2, num_samples=24, policy_samples=4, num_elites=8,
                     discount=0.95, use_constraints=False, score_after_rollout=after)
    from viploco.planning.constraints import make_limits

    na = DIMS.action
    limits = make_limits(q_range=np.tile([[-1.0, 1.0]], (DIMS.joints, 1)),
                         velocity_limit=np.full(DIMS.joints, 10.0), action_low=-np.ones(na),
                         action_high=np.ones(na), num_actions=na)
    y, _ = _state(CFG, 1)
    y0 = jax.tree.map(lambda l: l[0], y)
    ps, key = init_plan_state(cfg, na), jax.random.PRNGKey(4)
    out_ref = jax.jit(plan, static_argnums=(4, 6))(params, ps, y0, key, base, limits, cfg)
    fused = fused_planner(base)
    assert fused_planner(base) is fused                  # cached: one compilation
    out = jax.jit(plan, static_argnums=(4, 6))(params, ps, y0, key, fused, limits, cfg)
    np.testing.assert_allclose(out[0], out_ref[0], atol=1e-4)
    np.testing.assert_allclose(out[1].mean, out_ref[1].mean, atol=1e-4)
    np.testing.assert_allclose(out[2]["plan_return"], out_ref[2]["plan_return"], rtol=1e-4)
