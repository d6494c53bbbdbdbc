"""Config defaults (method numbers), small preset, dims, and full-size shapes via eval_shape."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import pytest

from viploco.model import (
    InternalModelConfig,
    ModelDims,
    Objective,
    init_params,
    initial_state,
    observe_step,
    small_model_config,
)
from viploco.model.config import LOSS_FIELDS, check_compatible


def test_defaults_match_method_numbers() -> None:
    c = InternalModelConfig()
    assert (c.deter, c.hidden, c.stoch, c.classes) == (512, 512, 32, 32)
    assert (c.enc_layers, c.enc_units, c.cnn_depth, c.cnn_kernel, c.cnn_min_res) == (
        2, 512, 16, 4, 4)
    assert (c.head_layers, c.head_units, c.head_std_min, c.head_std_max) == (2, 512, 0.1, 1.0)
    assert c.unimix == 0.01
    assert (c.kl_dyn, c.kl_rep, c.free_bits) == (0.5, 0.1, 1.0)
    assert (c.reward_scale, c.value_scale, c.cloning_scale) == (0.2, 0.2, 0.2)
    assert c.dt == 0.1 and c.imag_horizon == 5
    assert c.objective is Objective.VARIATIONAL
    assert (c.consistency_scale, c.consistency_reward_scale, c.consistency_value_scale,
            c.consistency_rho) == (20.0, 0.1, 0.1, 0.5)
    assert (c.lr, c.grad_clip) == (1e-4, 1000.0)


def test_small_preset_overrides_only_sizes() -> None:
    small, full = small_model_config(), InternalModelConfig()
    changed = {f.name for f in dataclasses.fields(full)
               if getattr(small, f.name) != getattr(full, f.name)}
    assert changed == {"deter", "hidden", "stoch", "classes", "enc_units", "cnn_depth",
                       "head_units"}


def test_objective_from_string_and_errors() -> None:
    assert InternalModelConfig(objective="consistency").objective is Objective.CONSISTENCY
    with pytest.raises(ValueError, match="objective"):
        InternalModelConfig(objective="contrastive")
    with pytest.raises(ValueError, match="unimix"):
        InternalModelConfig(unimix=1.0)
    with pytest.raises(ValueError, match="dt"):
        InternalModelConfig(dt=0.0)


def test_dims() -> None:
    go1 = ModelDims(proprio=45, action=12, joints=12)
    assert go1.com == 36 and go1.cnn_stages(InternalModelConfig()) == 4
    assert ModelDims(proprio=33, action=8, joints=8).com == 28  # TronA1-W
    with pytest.raises(ValueError, match="cannot be halved"):
        ModelDims(proprio=3, action=2, joints=2, depth_hw=(48, 64)).cnn_stages(
            InternalModelConfig())


def test_dims_from_batch() -> None:
    class Fake:
        proprio = jnp.zeros((2, 3, 33))
        action = jnp.zeros((2, 3, 8))
        depth = jnp.zeros((2, 3, 64, 64))
        com_state = jnp.zeros((2, 3, 28))

    d = ModelDims.from_batch(Fake)
    assert (d.proprio, d.action, d.joints, d.depth_hw) == (33, 8, 8, (64, 64))
    Fake.com_state = jnp.zeros((2, 3, 27))
    with pytest.raises(ValueError, match="12 \\+ 2\\*nj"):
        ModelDims.from_batch(Fake)


def test_check_compatible() -> None:
    cfg = small_model_config()
    check_compatible(cfg, dataclasses.replace(cfg, lr=3e-4, objective=Objective.CONSISTENCY))
    with pytest.raises(ValueError, match="deter"):
        check_compatible(cfg, dataclasses.replace(cfg, deter=64))
    with pytest.raises(ValueError, match="dt"):
        check_compatible(cfg, dataclasses.replace(cfg, dt=0.2))
    assert "dt" not in LOSS_FIELDS and "unimix" not in LOSS_FIELDS


def test_full_size_shapes_go1() -> None:
    """Paper sizes on a 64x64 image, traced abstractly (no compilation)."""
    cfg, dims, b = InternalModelConfig(), ModelDims(proprio=45, action=12, joints=12), 2
    params = jax.eval_shape(lambda k: init_params(k, cfg, dims), jax.random.PRNGKey(0))
    v = params.variables
    assert v["gru"]["Dense_0"]["kernel"].shape == (512 + 512, 3 * 512)
    assert v["depth_encoder"]["Conv_3"]["kernel"].shape == (4, 4, 64, 128)
    # embedding = proprio MLP 512 + CNN 4*4*128 = 2560, posterior input h + e
    assert v["post_net"]["Dense_0"]["kernel"].shape == (512 + 2560, 512)
    assert v["post_out"]["kernel"].shape == (512, 32 * 32)
    assert v["dynamics_out"]["kernel"].shape == (512, 6 + 12)
    assert v["estimator_out"]["kernel"].shape == (512, 36 - 2)

    def step(p):
        state = initial_state(p, b)
        return observe_step(p, state, jnp.zeros((b, 12)), jnp.zeros((b, 45)),
                            jnp.zeros((b, 64, 64)), jnp.ones((b,), bool), jax.random.PRNGKey(1))

    post, prior, stats = jax.eval_shape(step, params)
    assert (post.h.shape, post.z.shape, post.x.shape) == ((b, 512), (b, 1024), (b, 36))
    assert prior.x.shape == (b, 36) and stats.post_logp.shape == (b, 32, 32)
