"""Actor-critic networks: shapes, Gaussian log-prob/entropy, stop-gradient, sizes."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from policy_obs_helpers import DIMS, make_obs

from viploco.training.networks import (
    NetworkConfig,
    ObsDims,
    actor_dist,
    actor_mean_log_std,
    critic_value,
    estimated_velocity,
    init_actor_critic,
    model_feature_dim,
    small_network_config,
)

B = 4






@pytest.fixture(scope="module")
def params():
    return init_actor_critic(jax.random.PRNGKey(0), small_network_config(), DIMS)


@pytest.fixture(scope="module")
def obs():
    return make_obs(1, B)


@jax.jit
def forward(params, obs, action):
    """Everything the tests read, in one compiled call."""
    dist = actor_dist(params, obs)
    mean, log_std = actor_mean_log_std(params, obs)
    return {
        "sample": dist.sample(seed=jax.random.PRNGKey(2)),
        "mean": mean,
        "log_std": log_std,
        "log_prob": dist.log_prob(action),
        "entropy": dist.entropy(),
        "value": critic_value(params, obs),
        "velocity": estimated_velocity(params, obs),
    }


def test_output_shapes_and_finite(params, obs):
    out = forward(params, obs, jnp.zeros((B, DIMS.action)))
    expected = {"sample": (B, 3), "mean": (B, 3), "log_std": (3,), "log_prob": (B,),
                "entropy": (B,), "value": (B,), "velocity": (B, 3)}
    assert {k: v.shape for k, v in out.items()} == expected
    for v in out.values():
        assert np.all(np.isfinite(np.asarray(v)))


def test_initial_std_is_one(params, obs):
    out = forward(params, obs, jnp.zeros((B, DIMS.action)))
    np.testing.assert_array_equal(np.asarray(out["log_std"]), np.zeros(DIMS.action))
    # At init (std 1): entropy = na * 0.5 * log(2 pi e) = 3 * 1.4189385.
    np.testing.assert_allclose(np.asarray(out["entropy"]), 3 * 1.4189385, rtol=1e-6)


def test_gaussian_log_prob_and_entropy_match_formula(params, obs):
    std = np.array([1.0, 2.0, 0.5], dtype=np.float32)
    params2 = params.replace(
        actor={"params": {**params.actor["params"], "log_std": jnp.log(jnp.asarray(std))}}
    )
    a = np.array([[0.3, -1.0, 2.0]] * B, dtype=np.float32)
    out = forward(params2, obs, a)
    m = np.asarray(out["mean"])
    expected_lp = np.sum(
        -0.5 * ((a - m) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi), axis=-1
    )
    np.testing.assert_allclose(np.asarray(out["log_prob"]), expected_lp, rtol=1e-5)
    expected_ent = np.sum(0.5 * np.log(2 * math.pi * math.e * std**2))
    np.testing.assert_allclose(np.asarray(out["entropy"]), expected_ent, rtol=1e-6)


def _actor_loss(params, obs):
    return -jnp.sum(actor_dist(params, obs).log_prob(jnp.ones((B, DIMS.action))))


def _critic_loss(params, obs):
    return jnp.sum(critic_value(params, obs) ** 2)


@jax.jit
def gradients(params, obs):
    """Gradients of an actor loss and a critic loss w.r.t. both params and inputs."""
    ga_p, ga_o = jax.grad(_actor_loss, argnums=(0, 1))(params, obs)
    gc_p, gc_o = jax.grad(_critic_loss, argnums=(0, 1))(params, obs)
    return ga_p, ga_o, gc_p, gc_o


def _max_abs(tree) -> float:
    return max(float(np.max(np.abs(np.asarray(x)))) for x in jax.tree.leaves(tree))


def test_stop_gradient_on_model_feature(params, obs):
    ga_p, ga_o, gc_p, gc_o = gradients(params, obs)
    np.testing.assert_array_equal(np.asarray(ga_o.model_feature), 0.0)
    np.testing.assert_array_equal(np.asarray(gc_o.model_feature), 0.0)
    # ... although both outputs depend on the feature, so the zero is the stop-gradient,
    assert _max_abs(ga_o.command) > 0 and _max_abs(gc_o.privileged) > 0
    shifted = obs.replace(model_feature=obs.model_feature + 1.0)
    out0 = forward(params, obs, jnp.ones((B, DIMS.action)))
    out1 = forward(params, shifted, jnp.ones((B, DIMS.action)))
    assert not np.allclose(out0["log_prob"], out1["log_prob"])
    assert not np.allclose(out0["value"], out1["value"])
    # ... and gradients still reach the feature MLPs' own parameters.
    assert _max_abs(ga_p.actor_model_feature) > 0
    assert _max_abs(gc_p.critic_model_feature) > 0


def test_critic_has_its_own_model_feature_mlp(params, obs):
    ga_p, _, gc_p, _ = gradients(params, obs)
    assert _max_abs(gc_p.actor_model_feature) == 0 and _max_abs(gc_p.actor) == 0
    assert _max_abs(gc_p.history_encoder) == 0
    assert _max_abs(ga_p.critic_model_feature) == 0 and _max_abs(ga_p.critic) == 0
    assert _max_abs(ga_p.history_encoder) > 0  # the encoder is trained through the actor


def test_blind_config_ignores_model_feature():
    dims = ObsDims(proprio=10, privileged=7, action=3, model_feature=0)
    cfg = dataclasses.replace(small_network_config(use_model_feature=False), init_std=0.5)
    p = init_actor_critic(jax.random.PRNGKey(0), cfg, dims)
    assert p.actor_model_feature is None and p.critic_model_feature is None
    np.testing.assert_allclose(np.asarray(p.actor["params"]["log_std"]), math.log(0.5), rtol=1e-6)
    o = make_obs(1, B, dims)
    assert o.model_feature.shape == (B, 0)
    out = forward(p, o, jnp.zeros((B, 3)))
    assert out["mean"].shape == (B, 3) and out["value"].shape == (B,)
    assert np.all(np.isfinite(np.asarray(out["value"])))


def test_full_size_layers():
    dims = ObsDims(proprio=45, privileged=40, action=12, model_feature=model_feature_dim(36))
    assert dims.model_feature == 692
    shapes = jax.eval_shape(lambda k: init_actor_critic(k, NetworkConfig(), dims),
                            jax.random.PRNGKey(0))
    hist = shapes.history_encoder["params"]["MLP_0"]
    assert [hist[f"Dense_{i}"]["kernel"].shape for i in range(3)] == [
        (5 * 45, 256), (256, 128), (128, 35)]
    wm = shapes.actor_model_feature["params"]["MLP_0"]
    assert [wm[f"Dense_{i}"]["kernel"].shape for i in range(3)] == [(692, 64), (64, 64), (64, 32)]
    actor = shapes.actor["params"]["MLP_0"]
    assert [actor[f"Dense_{i}"]["kernel"].shape for i in range(4)] == [
        (35 + 3 + 32, 256), (256, 128), (128, 64), (64, 12)]
    critic = shapes.critic["params"]["MLP_0"]
    assert [critic[f"Dense_{i}"]["kernel"].shape for i in range(4)] == [
        (40 + 187 + 32 + 45, 512), (512, 256), (256, 128), (128, 1)]


def test_init_deterministic_per_seed():
    a = init_actor_critic(jax.random.PRNGKey(3), small_network_config(), DIMS)
    b = init_actor_critic(jax.random.PRNGKey(3), small_network_config(), DIMS)
    c = init_actor_critic(jax.random.PRNGKey(4), small_network_config(), DIMS)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not np.allclose(a.critic["params"]["MLP_0"]["Dense_0"]["kernel"],
                           c.critic["params"]["MLP_0"]["Dense_0"]["kernel"])


def test_clear_errors(params, obs):
    with pytest.raises(ValueError, match="use_model_feature"):
        init_actor_critic(jax.random.PRNGKey(0), small_network_config(),
                          ObsDims(proprio=10, privileged=7, action=3, model_feature=0))
    with pytest.raises(ValueError, match="history"):
        actor_dist(params, obs.replace(history=jnp.zeros((B, 4, 10))))
    with pytest.raises(ValueError, match="model_feature"):
        actor_dist(params, obs.replace(model_feature=jnp.zeros((B, 19))))
