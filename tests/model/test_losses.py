"""Loss targets, both objectives, train_step (loss goes down, no NaN, determinism)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.model import Objective, com_targets, make_optimizer, model_loss, train_step
from viploco.model.losses import masked_mean, rollout_mask, shift_time

COMMON = {"model/loss", "model/cloning_nll", "model/com_post_mse", "model/com_prior_mse",
          "model/com_post_fvu", "model/com_prior_fvu",
          "model/kl", "model/kl_dyn", "model/kl_rep", "model/reward_nll", "model/value_nll",
          "model/post_entropy", "model/prior_entropy", "model/mass", "model/inertia",
          "model/grad_norm"}
ONLY = {Objective.VARIATIONAL: {"model/kl_loss", "model/recon_proprio", "model/recon_depth"},
        Objective.CONSISTENCY: {"model/consistency"}}


def test_com_targets_hand_values() -> None:
    # one env, 3 steps, dx = 14 (nj = 1); base xy = (1, 2), (1.5, 2.5), (9, 9) with a reset at t=2
    com = jnp.zeros((3, 1, 14))
    com = com.at[:, 0, 0].set(jnp.array([1.0, 1.5, 9.0])).at[:, 0, 1].set(
        jnp.array([2.0, 2.5, 9.0]))
    com = com.at[:, 0, 2].set(0.3).at[:, 0, 6].set(5.0)
    is_first = jnp.array([[True], [False], [True]])
    post_t, prior_t, mask = com_targets(com, is_first)
    np.testing.assert_array_equal(post_t[..., :2], 0.0)
    np.testing.assert_array_equal(post_t[..., 2:], com[..., 2:])
    np.testing.assert_allclose(prior_t[1, 0, :2], [0.5, 0.5])
    np.testing.assert_array_equal(prior_t[..., 2:], com[..., 2:])
    np.testing.assert_array_equal(mask[:, 0], [False, True, False])


def test_shift_and_masked_mean() -> None:
    a = jnp.arange(4.0)
    np.testing.assert_array_equal(shift_time(a, 0), a)
    np.testing.assert_array_equal(shift_time(a, 2, -1.0), [2.0, 3.0, -1.0, -1.0])
    np.testing.assert_allclose(masked_mean(a, jnp.array([True, False, True, False])), 1.0)
    np.testing.assert_array_equal(masked_mean(a, jnp.zeros(4, bool)), 0.0)


def test_rollout_mask_hand_values() -> None:
    # T = 5, one env, reset at t = 3
    is_first = jnp.array([[True], [False], [False], [True], [False]])
    m = np.asarray(rollout_mask(is_first, 2))[..., 0].astype(int)
    np.testing.assert_array_equal(m[0], [1, 1, 1, 1, 1])
    np.testing.assert_array_equal(m[1], [1, 1, 0, 1, 0])  # t=2 -> 3 crosses the reset
    np.testing.assert_array_equal(m[2], [1, 0, 0, 0, 0])  # t=1 -> 3, t=3 -> 5 (end)


def test_config_mismatch_is_refused(params, batch, cfg) -> None:
    with pytest.raises(ValueError, match="deter"):
        jax.eval_shape(lambda p: model_loss(p, batch, jax.random.PRNGKey(0),
                                            dataclasses.replace(cfg, deter=64)), params)
    # loss-only changes are fine (traced abstractly, nothing compiled)
    loss, metrics = jax.eval_shape(lambda p: model_loss(
        p, batch, jax.random.PRNGKey(0), dataclasses.replace(cfg, kl_scale=2.0)), params)
    assert loss.shape == ()


def _assert_complete(metrics, objective) -> None:
    assert set(metrics) == COMMON | ONLY[objective]
    for name, v in metrics.items():
        assert np.shape(v) == (), name
        assert np.isfinite(v), name


def test_metrics_complete_scalar_finite(train_run, consistency_metrics) -> None:
    for metrics in train_run["history"]:
        _assert_complete(metrics, Objective.VARIATIONAL)
    for leaf in jax.tree.leaves(train_run["params"]):
        assert np.isfinite(np.asarray(leaf)).all()
    _assert_complete(dict(consistency_metrics, **{"model/grad_norm": 0.0}),
                     Objective.CONSISTENCY)


def test_consistency_train_step_traces(params, batch, cfg) -> None:
    """The consistency gradient path traces with the right structure (nothing compiled)."""
    c = dataclasses.replace(cfg, objective=Objective.CONSISTENCY)
    opt = make_optimizer(c).init(params)
    new_params, _, metrics = jax.eval_shape(
        lambda p, o: train_step(p, o, batch, jax.random.PRNGKey(0), c), params, opt)
    assert jax.tree.structure(new_params) == jax.tree.structure(params)
    assert set(metrics) == COMMON | ONLY[Objective.CONSISTENCY]


def _assert_loss_goes_down(run) -> None:
    losses = [float(m["model/loss"]) for m in run["history"]]
    assert len(losses) >= 10
    assert losses[-1] < 0.9 * losses[0], losses


def test_train_steps_reduce_loss(train_run) -> None:
    _assert_loss_goes_down(train_run)


@pytest.mark.slow
def test_consistency_train_steps_reduce_loss(train_run_consistency) -> None:
    _assert_loss_goes_down(train_run_consistency)
    _assert_complete(train_run_consistency["history"][-1], Objective.CONSISTENCY)


def test_train_step_deterministic(train_run) -> None:
    first, again = train_run["history"][0], train_run["first_again"]
    for name in first:
        np.testing.assert_array_equal(first[name], np.asarray(again[name]), err_msg=name)


def test_kl_terms_respect_free_bits(train_run, cfg) -> None:
    m = train_run["history"][0]
    assert m["model/kl_dyn"] >= cfg.free_bits - 1e-6
    assert m["model/kl_rep"] >= cfg.free_bits - 1e-6
    np.testing.assert_allclose(
        m["model/kl_loss"], cfg.kl_dyn * m["model/kl_dyn"] + cfg.kl_rep * m["model/kl_rep"],
        rtol=1e-5)


def _com_terms(m, c) -> float:
    """The two weighted CoM terms: normalised errors (fraction of variance unexplained) with
    ``com_loss_normalized`` (the default), plain MSE (Eq. 2 as written) without."""
    kind = "fvu" if c.com_loss_normalized else "mse"
    return (c.com_post_scale * m[f"model/com_post_{kind}"]
            + c.com_prior_scale * m[f"model/com_prior_{kind}"])


def test_variational_loss_is_weighted_sum(train_run, cfg) -> None:
    m, c = train_run["history"][0], cfg
    total = (c.reward_scale * m["model/reward_nll"] + c.value_scale * m["model/value_nll"]
             + c.kl_scale * m["model/kl_loss"] + c.cloning_scale * m["model/cloning_nll"]
             + _com_terms(m, c)
             + c.recon_proprio_scale * m["model/recon_proprio"]
             + c.recon_depth_scale * m["model/recon_depth"])
    np.testing.assert_allclose(m["model/loss"], total, rtol=1e-5)


def test_consistency_loss_is_weighted_sum(consistency_metrics, cfg) -> None:
    m, c = consistency_metrics, cfg
    total = (c.consistency_scale * m["model/consistency"]
             + c.consistency_reward_scale * m["model/reward_nll"]
             + c.consistency_value_scale * m["model/value_nll"]
             + c.cloning_scale * m["model/cloning_nll"] + _com_terms(m, c))
    np.testing.assert_allclose(m["model/loss"], total, rtol=1e-5)
    assert m["model/consistency"] > 0


def test_com_targets_in_the_heading_frame_by_hand() -> None:
    """Heading frame (default): yaw, displacement and velocity relative to the anchor's
    heading, the yaw change wrapped across +-pi; an unbounded joint's angle relative to the
    anchor. The robot faces yaw 3.0 (almost -x) and moves 1 m along world +x: backwards."""
    com = jnp.zeros((2, 1, 14))  # nj = 1
    com = com.at[1, 0, 0].set(1.0).at[:, 0, 2].set(0.3)
    com = com.at[0, 0, 5].set(3.0).at[1, 0, 5].set(-3.0)  # yaw crosses +-pi
    com = com.at[1, 0, 6].set(1.0).at[1, 0, 8].set(0.2)  # world velocity (1, 0, 0.2)
    com = com.at[0, 0, 12].set(10.0).at[1, 0, 12].set(12.0).at[:, 0, 13].set(20.0)
    is_first = jnp.array([[True], [False]])
    post, prior, mask = com_targets(com, is_first, True, (0,))
    c3, s3 = np.cos(3.0), np.sin(3.0)
    # posterior at t = 1: xy, yaw, wheel angle 0; velocity seen from heading -3.0
    np.testing.assert_allclose(post[1, 0, [0, 1, 5, 12]], 0.0)
    np.testing.assert_allclose(post[1, 0, 6:9], [c3, s3, 0.2], atol=1e-6)
    np.testing.assert_allclose(post[1, 0, [2, 13]], [0.3, 20.0])
    # prior at t = 1 from the anchor at t = 0 (heading 3.0)
    np.testing.assert_allclose(prior[1, 0, 0:2], [c3, -s3], atol=1e-6)
    np.testing.assert_allclose(prior[1, 0, 5], 2 * np.pi - 6.0, atol=1e-5)
    np.testing.assert_allclose(prior[1, 0, 6:9], [c3, -s3, 0.2], atol=1e-6)
    np.testing.assert_allclose(prior[1, 0, 12], 2.0)
    np.testing.assert_array_equal(mask[:, 0], [False, True])
    # world frame (bundles from before 2026-12-18): only xy and the unbounded joint anchored
    post_w, prior_w, _ = com_targets(com, is_first, False, (0,))
    np.testing.assert_allclose(post_w[1, 0, 5:9], [-3.0, 1.0, 0.0, 0.2])
    np.testing.assert_allclose(prior_w[1, 0, [0, 1, 5, 12]], [1.0, 0.0, -3.0, 2.0])


def test_latent_mse_averages_every_entry_by_hand() -> None:
    """One-hot prediction against a uniform target over C classes: each latent's squared
    error sums to (1 - 1/C)^2 + (C - 1)/C^2 = (C - 1)/C; the mean over its C entries is
    (C - 1)/C^2 (TD-MPC2's elementwise MSE; a sum over classes would be C times that)."""
    from viploco.model.losses import latent_mse

    S, C = 3, 4
    probs = jnp.zeros((2, S, C)).at[..., 0].set(1.0)
    target = jnp.full((2, S, C), 1.0 / C)
    np.testing.assert_allclose(latent_mse(probs, target), [(C - 1) / C**2] * 2, rtol=1e-6)
    np.testing.assert_array_equal(latent_mse(target, target), [0.0, 0.0])
