"""HIM-Loco baseline: the estimator's Sinkhorn, losses and transitions by hand; PPO never moves
it (a training run of it: tests/training/test_baselines.py)."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from policy_obs_helpers import DIMS, make_obs

from viploco.training import him
from viploco.training.networks import (
    HistoryEncoderKind,
    actor_dist,
    critic_value,
    init_actor_critic,
    small_network_config,
)
from viploco.training.ppo import PPOBatch, PPOConfig, make_ppo_optimizer, ppo_update

CFG = him.small_him_config()
NET = dataclasses.replace(small_network_config(use_model_feature=False),
                          history_encoder=HistoryEncoderKind.HIM)


def _reference_sinkhorn(scores: np.ndarray, eps: float, iters: int) -> np.ndarray:
    """The published iteration written out in float64 (transpose, total mass 1, then per
    iteration prototypes to 1/K and samples to 1/B; rows scaled back to sum 1)."""
    q = np.exp(scores / eps).T
    k, b = q.shape
    q = q / q.sum()
    for _ in range(iters):
        q = q / q.sum(axis=1, keepdims=True) / k
        q = q / q.sum(axis=0, keepdims=True) / b
    return (q * b).T


def test_sinkhorn_matches_the_published_iteration():
    rng = np.random.default_rng(0)
    scores = rng.uniform(-1, 1, size=(6, 4))  # cosine scores lie in [-1, 1]
    got = np.asarray(him.sinkhorn(jnp.asarray(scores, jnp.float32), 0.05, 3))
    np.testing.assert_allclose(got, _reference_sinkhorn(scores, 0.05, 3), rtol=2e-4, atol=1e-6)
    np.testing.assert_allclose(got.sum(axis=1), 1.0, rtol=1e-5)   # each sample's assignment
    # equal scores: every sample spread evenly over the prototypes
    np.testing.assert_allclose(np.asarray(him.sinkhorn(jnp.zeros((5, 4)), 0.05, 3)), 0.25,
                               rtol=1e-6)


def test_sinkhorn_leaves_masked_samples_out():
    rng = np.random.default_rng(1)
    scores = jnp.asarray(rng.uniform(-1, 1, size=(7, 4)), jnp.float32)
    keep = jnp.array([1, 0, 1, 1, 0, 1, 1], bool)
    got = np.asarray(him.sinkhorn(scores, 0.05, 3, keep))
    np.testing.assert_array_equal(got[~np.asarray(keep)], 0.0)
    alone = np.asarray(him.sinkhorn(scores[keep], 0.05, 3))
    np.testing.assert_allclose(got[np.asarray(keep)], alone, rtol=1e-5, atol=1e-7)


def _zero_params(params: dict) -> dict:
    return jax.tree.map(jnp.zeros_like, params)


def test_losses_by_hand_with_an_untrained_zero_estimator():
    """Zero weights: v_hat = 0 and z = 0, so every score is 0 and the assignments uniform.
    Velocity loss = mean over valid rows and 3 axes of v^2; swap loss = log(K) / K."""
    params = _zero_params(him.init_him(jax.random.PRNGKey(0), CFG, 5, 10))
    vel = jnp.array([[1.0, 2.0, 2.0], [3.0, 0.0, 0.0], [100.0, 100.0, 100.0]])
    batch = him.HIMBatch(history=jnp.ones((3, 5, 10)), next_frame=jnp.ones((3, 10)),
                         next_velocity=vel, valid=jnp.array([True, True, False]))
    _, met = him.him_loss(params, batch, CFG)
    # rows 0 and 1: (1 + 4 + 4 + 9) / 6 = 3; the invalid row (100s) is left out
    np.testing.assert_allclose(float(met["him/velocity_loss"]), 3.0, rtol=1e-6)
    k = CFG.prototypes
    np.testing.assert_allclose(float(met["him/swap_loss"]), math.log(k) / k, rtol=1e-5)
    np.testing.assert_allclose(float(met["him/valid_fraction"]), 2.0 / 3.0, rtol=1e-6)


def test_next_step_batch_pairs_each_step_with_the_following_one():
    T, B, P = 3, 2, 4
    hist = jnp.arange(T * B * 2 * P, dtype=jnp.float32).reshape(T, B, 2, P)
    vel = jnp.arange(T * B * 3, dtype=jnp.float32).reshape(T, B, 3)
    ended = jnp.array([[False, True], [False, False], [True, False]])
    last_frame, last_vel = -jnp.ones((B, P)), -2 * jnp.ones((B, 3))
    b = him.next_step_batch(hist, vel, ended, last_frame, last_vel)
    np.testing.assert_array_equal(b.next_frame[0], hist[1, :, -1])
    np.testing.assert_array_equal(b.next_frame[1], hist[2, :, -1])
    np.testing.assert_array_equal(b.next_frame[2], last_frame)
    np.testing.assert_array_equal(b.next_velocity[:2], vel[1:])
    np.testing.assert_array_equal(b.next_velocity[2], last_vel)
    np.testing.assert_array_equal(b.valid, ~ended)


def test_actor_reads_the_current_frame_and_the_detached_estimate():
    params = init_actor_critic(jax.random.PRNGKey(0), NET, DIMS)
    obs = make_obs(0, 4)
    w0 = params.actor["params"]["MLP_0"]["Dense_0"]["kernel"]
    assert w0.shape[0] == DIMS.proprio + CFG.out_dim + 3   # frame | v_hat, z | command

    def mean(hist_params):
        return actor_dist(params.replace(history_encoder=hist_params), obs).mean().sum()

    grads = jax.grad(mean)(params.history_encoder)
    assert all(float(jnp.abs(g).max()) == 0.0 for g in jax.tree.leaves(grads))
    # the estimate does move the action
    other = jax.tree.map(lambda a: a + 0.5, params.history_encoder)
    assert not np.allclose(actor_dist(params, obs).mean(),
                           actor_dist(params.replace(history_encoder=other), obs).mean())


def test_ppo_update_never_moves_the_estimator():
    params = init_actor_critic(jax.random.PRNGKey(1), NET, DIMS)
    cfg = PPOConfig(num_epochs=2, num_minibatches=2)
    obs = make_obs(1, 8)
    a = jnp.asarray(np.random.default_rng(2).normal(size=(8, DIMS.action)), jnp.float32)
    batch = PPOBatch(obs=obs, actions=a, old_log_probs=actor_dist(params, obs).log_prob(a),
                     old_values=critic_value(params, obs), advantages=jnp.linspace(-1, 1, 8),
                     returns=jnp.linspace(0, 2, 8), true_lin_vel=jnp.ones((8, 3)))
    opt = make_ppo_optimizer(cfg).init(params)
    new, *_ = ppo_update(params, opt, jnp.float32(1e-3), batch, jax.random.PRNGKey(0), cfg)
    for x, y in zip(jax.tree.leaves(params.history_encoder), jax.tree.leaves(new.history_encoder)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not np.allclose(params.actor["params"]["MLP_0"]["Dense_0"]["kernel"],
                           new.actor["params"]["MLP_0"]["Dense_0"]["kernel"])


def test_him_update_lowers_its_loss_on_a_fixed_batch():
    rng = np.random.default_rng(3)
    hist = jnp.asarray(rng.normal(size=(64, 5, 10)), jnp.float32)
    # the next velocity is a linear function of the history: learnable
    vel = hist[:, -1, :3] * 0.5
    batch = him.HIMBatch(history=hist, next_frame=hist[:, -1], next_velocity=vel,
                         valid=jnp.ones((64,), bool))
    cfg = dataclasses.replace(CFG, learning_rate=3e-3)
    params = him.init_him(jax.random.PRNGKey(0), cfg, 5, 10)
    opt = him.make_him_optimizer(cfg, 1e-3).init(params)
    before = float(him.him_loss(params, batch, cfg)[1]["him/velocity_loss"])
    upd = jax.jit(lambda p, o, k: him.him_update(p, o, batch, k, cfg, jnp.float32(1e-3), 4, 4))
    for i in range(5):
        params, opt, _ = upd(params, opt, jax.random.PRNGKey(i))
    after = float(him.him_loss(params, batch, cfg)[1]["him/velocity_loss"])
    assert after < 0.5 * before


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="temperature"):
        him.HIMConfig(temperature=0.0)
    with pytest.raises(ValueError, match="learning_rate"):
        him.HIMConfig(learning_rate=-1.0)

