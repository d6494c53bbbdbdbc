"""PPO: GAE by hand, clipped objectives, adaptive lr, update step, bandit learning smoke."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from policy_obs_helpers import DIMS, make_obs

from viploco.precision import MatmulPrecision, dot_precisions
from viploco.training.networks import (
    PolicyObs,
    actor_dist,
    critic_value,
    estimated_velocity,
    init_actor_critic,
    small_network_config,
)
from viploco.training.ppo import (
    PPOBatch,
    PPOConfig,
    adapt_learning_rate,
    compute_gae,
    explained_variance,
    make_ppo_optimizer,
    ppo_loss,
    ppo_update,
)


@pytest.fixture(scope="module")
def params():
    return init_actor_critic(jax.random.PRNGKey(0), small_network_config(), DIMS)


# ----------------------------------------------------------------------------- GAE

gae_jit = jax.jit(compute_gae)  # gamma / lam traced: one compilation for all (3, 2) cases


def test_gae_hand_computed_termination_and_truncation():
    # gamma = lam = 0.5; column 0: termination after t=1; column 1: time-out after t=1.
    rewards = jnp.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    values = jnp.array([[0.5, 0.5], [1.0, 1.0], [2.0, 2.0]])
    dones = jnp.array([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    truncations = jnp.array([[0.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    last_value = jnp.array([4.0, 4.0])
    adv, ret = gae_jit(rewards, values, dones, last_value, 0.5, 0.5, truncations)
    # t=2: delta = 3 + 0.5 * 4 - 2 = 3                      -> A = 3 (both columns)
    # t=1, termination: delta = 2 - 1 = 1                   -> A = 1
    # t=1, time-out:    r~ = 2 + 0.5 * V(s_1) = 2.5; delta = 2.5 - 1 = 1.5 -> A = 1.5
    # t=0: delta = 1 + 0.5 * 1 - 0.5 = 1; A = 1 + 0.25 * A_1 -> 1.25 / 1.375
    expected_adv = np.array([[1.25, 1.375], [1.0, 1.5], [3.0, 3.0]])
    np.testing.assert_allclose(np.asarray(adv), expected_adv, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ret), expected_adv + np.asarray(values), rtol=1e-6)
    # A time-out flagged only in `truncations` (dones = 0) is still an episode end.
    adv2, _ = gae_jit(rewards, values, dones.at[1, 1].set(0.0), last_value, 0.5, 0.5,
                      truncations)
    np.testing.assert_allclose(np.asarray(adv2), expected_adv, rtol=1e-6)


def test_gae_lambda_one_no_dones_is_discounted_return():
    rewards = jnp.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    values = jnp.array([[0.3, 0.0], [-0.2, 0.0], [0.7, 0.0]])
    zeros = jnp.zeros((3, 2))
    _, ret = gae_jit(rewards, values, zeros, jnp.array([10.0, 10.0]), 0.9, 1.0, zeros)
    expected = [1 + 0.9 * 2 + 0.81 * 3 + 0.729 * 10, 2 + 0.9 * 3 + 0.81 * 10, 3 + 0.9 * 10]
    ret = np.asarray(ret)
    np.testing.assert_allclose(ret[:, 0], expected, rtol=1e-6)
    np.testing.assert_allclose(ret[:, 1], expected, rtol=1e-6)  # independent of the values


# ----------------------------------------------------------------------------- loss

ZERO_AUX = PPOConfig(entropy_coef=0.0, value_loss_coef=0.0, velocity_loss_coef=0.0)
# (ratio new/old, advantage, clipped?) per sample; each sample is its own 1-element minibatch.
CLIP_CASES = [(1.5, 1.0, True), (0.5, -1.0, True), (1.5, -1.0, False), (0.5, 1.0, False),
              (1.1, 1.0, False)]
RETURN_OFFSETS = np.array([1.0, -1.0, 1.0, -1.0, 1.0], dtype=np.float32)  # returns - V
VEL_OFFSETS = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0],
                        [0.0, 0.0, 3.0]], dtype=np.float32)  # true_lin_vel - estimate


@jax.jit
def _network_outputs(params, obs, actions):
    return (actor_dist(params, obs).log_prob(actions), critic_value(params, obs),
            estimated_velocity(params, obs))


@functools.partial(jax.jit, static_argnums=2)
def per_sample_loss_and_grad(params, batches: PPOBatch, cfg: PPOConfig):
    """ppo_loss value, metrics and gradient for each (1-sample) minibatch of ``batches``."""
    fn = jax.value_and_grad(ppo_loss, has_aux=True)
    return jax.vmap(fn, in_axes=(None, 0, None))(params, batches, cfg)


@pytest.fixture(scope="module")
def clip_results(params):
    """Losses of 5 one-sample minibatches with set ratios, value and velocity errors."""
    s = len(CLIP_CASES)
    obs = make_obs(3, s)
    actions = jnp.full((s, 3), 0.25)
    log_prob, value, vel = _network_outputs(params, obs, actions)
    ratios = jnp.array([c[0] for c in CLIP_CASES])
    batches = PPOBatch(
        obs=obs,
        actions=actions,
        old_log_probs=log_prob - jnp.log(ratios),
        old_values=value - 0.5,  # V - V_old = 0.5 > eps -> V_clip = V - 0.3
        advantages=jnp.array([c[1] for c in CLIP_CASES]),
        returns=value + RETURN_OFFSETS,
        true_lin_vel=vel + VEL_OFFSETS,
    )
    # add the minibatch axis of size 1: leaves (5, 1, ...)
    batches = jax.tree.map(lambda x: x[:, None], batches)
    return per_sample_loss_and_grad(params, batches, ZERO_AUX)


@pytest.mark.parametrize("case", range(len(CLIP_CASES)))
def test_clipped_surrogate(clip_results, case):
    ratio, advantage, clipped = CLIP_CASES[case]
    (loss, metrics), grads = jax.tree.map(lambda x: np.asarray(x)[case], clip_results)
    eps = ZERO_AUX.clip_eps
    expected = -min(ratio * advantage, float(np.clip(ratio, 1 - eps, 1 + eps)) * advantage)
    np.testing.assert_allclose(metrics["policy_loss"], expected, rtol=1e-5)
    np.testing.assert_allclose(loss, expected, rtol=1e-5)  # all other terms weighted 0
    grad_max = max(float(np.max(np.abs(g))) for g in jax.tree.leaves(grads))
    if clipped:
        assert grad_max == 0.0
    else:
        assert grad_max > 0.0
    assert float(metrics["clip_fraction"]) == (1.0 if abs(ratio - 1) > eps else 0.0)
    np.testing.assert_allclose(metrics["approx_kl"], (ratio - 1) - np.log(ratio), rtol=1e-4)


def test_clipped_value_loss_and_velocity_loss(clip_results):
    (_, metrics), _ = clip_results
    # returns - V = +1: max(1^2, (1 + 0.3)^2) = 1.69; returns - V = -1: max(1^2, 0.7^2) = 1.
    expected_value = np.where(RETURN_OFFSETS > 0, 1.69, 1.0)
    np.testing.assert_allclose(np.asarray(metrics["value_loss"]), expected_value, rtol=1e-5)
    expected_vel = np.mean(VEL_OFFSETS**2, axis=-1)
    np.testing.assert_allclose(np.asarray(metrics["velocity_loss"]), expected_vel, rtol=1e-4,
                               atol=1e-6)


def test_adaptive_learning_rate_rule():
    cfg = PPOConfig()
    lr = jnp.float32(1e-3)
    np.testing.assert_allclose(float(adapt_learning_rate(lr, 0.05, cfg)), 1e-3 / 1.5, rtol=1e-6)
    np.testing.assert_allclose(float(adapt_learning_rate(lr, 0.001, cfg)), 1.5e-3, rtol=1e-6)
    np.testing.assert_allclose(float(adapt_learning_rate(lr, 0.01, cfg)), 1e-3, rtol=1e-6)
    np.testing.assert_allclose(float(adapt_learning_rate(jnp.float32(1e-2), 0.0, cfg)), 1e-2)
    np.testing.assert_allclose(float(adapt_learning_rate(jnp.float32(1e-5), 1.0, cfg)), 1e-5)
    fixed = dataclasses.replace(cfg, adaptive_lr=False)
    np.testing.assert_allclose(float(adapt_learning_rate(lr, 1.0, fixed)), 1e-3)


def test_explained_variance():
    ev = jax.jit(explained_variance)
    r = jnp.array([1.0, 2.0, 3.0, 4.0])
    assert float(ev(r, r)) == 1.0
    assert float(ev(jnp.zeros(4), r)) == pytest.approx(0.0, abs=1e-6)
    # values = returns - [1, -1, 1, -1]: Var(err) = 1, Var(returns) = 1.25 -> 1 - 0.8 = 0.2
    assert float(ev(r - jnp.array([1.0, -1.0, 1.0, -1.0]), r)) == pytest.approx(0.2, rel=1e-5)
    assert float(ev(jnp.zeros(4), jnp.ones(4))) == 0.0


# ----------------------------------------------------------------------------- update

BANDIT_ENVS = 256
BANDIT_PPO = PPOConfig(num_epochs=4, num_minibatches=2, learning_rate=3e-3)


@functools.partial(jax.jit, static_argnums=4)
def bandit_iteration(params, opt_state, lr, key, cfg: PPOConfig):
    """One PPO iteration on a contextual 1-step bandit: reward = -||a - command||^2.

    The rollout is time-major (T=1, B) like the trainer's, so ppo_update flattens it.
    """
    k_obs, k_act, k_upd = jax.random.split(key, 3)
    obs = PolicyObs(
        history=jnp.zeros((BANDIT_ENVS, DIMS.history_len, DIMS.proprio)),
        command=jax.random.uniform(k_obs, (BANDIT_ENVS, 3), minval=-1.0, maxval=1.0),
        model_feature=jnp.zeros((BANDIT_ENVS, DIMS.model_feature)),
        privileged=jnp.zeros((BANDIT_ENVS, DIMS.privileged)),
        scan=jnp.zeros((BANDIT_ENVS, DIMS.scan)),
    )
    dist = actor_dist(params, obs)
    actions, log_probs = dist.sample_and_log_prob(seed=k_act)
    rewards = -jnp.sum(jnp.square(actions - obs.command), axis=-1)
    values = critic_value(params, obs)
    adv, ret = compute_gae(rewards[None], values[None], jnp.ones((1, BANDIT_ENVS)),
                           jnp.zeros(BANDIT_ENVS), cfg.gamma, cfg.gae_lambda)
    batch = PPOBatch(obs, actions, log_probs, values, adv[0], ret[0],
                     true_lin_vel=jnp.zeros((BANDIT_ENVS, 3)))
    batch = jax.tree.map(lambda x: x[None], batch)  # (T=1, B, ...)
    params, opt_state, lr, metrics = ppo_update(params, opt_state, lr, batch, k_upd, cfg)
    return params, opt_state, lr, jnp.mean(rewards), metrics


def _max_abs_diff(a, b) -> float:
    diffs = jax.tree.map(lambda x, y: np.max(np.abs(np.asarray(x) - np.asarray(y))), a, b)
    return max(float(d) for d in jax.tree.leaves(diffs))


def test_ppo_update_is_deterministic_and_reports_metrics(params):
    opt_state = make_ppo_optimizer(BANDIT_PPO).init(params)
    lr = jnp.float32(BANDIT_PPO.learning_rate)
    out1 = bandit_iteration(params, opt_state, lr, jax.random.PRNGKey(8), BANDIT_PPO)
    out2 = bandit_iteration(params, opt_state, lr, jax.random.PRNGKey(8), BANDIT_PPO)
    for a, b in zip(jax.tree.leaves(out1), jax.tree.leaves(out2), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    new_params, new_opt_state, new_lr, _, metrics = out1
    expected_keys = {"loss", "policy_loss", "value_loss", "entropy", "velocity_loss", "approx_kl",
                     "clip_fraction", "grad_norm", "lr", "explained_variance"}
    assert set(metrics) == expected_keys
    m = {k: float(v) for k, v in metrics.items()}
    assert all(np.isfinite(v) for v in m.values())
    # The loss is the documented weighted sum (exact for the per-step means too).
    c = BANDIT_PPO
    combined = (m["policy_loss"] + c.value_loss_coef * m["value_loss"]
                - c.entropy_coef * m["entropy"] + c.velocity_loss_coef * m["velocity_loss"])
    assert m["loss"] == pytest.approx(combined, rel=1e-5, abs=1e-6)
    assert float(new_opt_state.hyperparams["learning_rate"]) == pytest.approx(float(new_lr))
    assert m["lr"] == pytest.approx(float(new_lr))
    # 8 minibatch steps, the adaptive rule on all but the first: lr = 3e-3 * 1.5^k, |k| <= 7.
    k = np.log(float(new_lr) / 3e-3) / np.log(1.5)
    assert abs(k - round(k)) < 1e-3 and abs(k) <= 7
    assert _max_abs_diff(new_params, params) > 0


def test_first_minibatch_step_keeps_the_learning_rate(params):
    # one epoch of one minibatch: the only KL estimate compares the rollout policy with
    # itself (0), which the rule would read as "raise the rate"; the update keeps it
    cfg = dataclasses.replace(BANDIT_PPO, num_epochs=1, num_minibatches=1)
    opt_state = make_ppo_optimizer(cfg).init(params)
    lr = jnp.float32(cfg.learning_rate)
    # a function of its own: a jit of bandit_iteration's function would share its cache
    once = jax.jit(lambda *a: bandit_iteration.__wrapped__(*a, cfg))
    *_, new_lr, _, metrics = once(params, opt_state, lr, jax.random.PRNGKey(3))
    assert float(metrics["approx_kl"]) == pytest.approx(0.0, abs=1e-6)
    assert float(new_lr) == pytest.approx(cfg.learning_rate)


def test_matmul_precision_reaches_every_product_of_the_update(params):
    """``PPOConfig.matmul_precision`` sets the dot algorithm of every matrix product that
    ``ppo_update`` traces (the loss's forward and backward passes); the default leaves them
    to the backend. (BF16 means the backend default on the CPU: F32 is checked here.)"""
    obs = make_obs(0, 8)
    batch = PPOBatch(obs, jnp.zeros((8, DIMS.action)), jnp.zeros(8), jnp.zeros(8), jnp.ones(8),
                     jnp.ones(8), jnp.zeros((8, 3)))

    def precisions(cfg):
        opt_state = make_ppo_optimizer(cfg).init(params)
        fn = functools.partial(ppo_update, cfg=cfg)
        jaxpr = jax.make_jaxpr(fn)(params, opt_state, jnp.float32(1e-3), batch,
                                   jax.random.PRNGKey(0))
        return dot_precisions(jaxpr.jaxpr)

    cfg = PPOConfig(num_epochs=1, num_minibatches=2)
    default = precisions(cfg)
    assert default and all(p is None for p in default)
    f32 = precisions(dataclasses.replace(cfg, matmul_precision=MatmulPrecision.F32))
    assert len(f32) == len(default)
    assert {str(p) for p in f32} == {"F32_F32_F32"}
    assert PPOConfig(matmul_precision="bf16").matmul_precision is MatmulPrecision.BF16
    with pytest.raises(ValueError, match="matmul_precision"):
        PPOConfig(matmul_precision="fp8")


def test_ppo_update_rejects_indivisible_batch(params):
    obs = make_obs(0, 6)
    batch = PPOBatch(obs, jnp.zeros((6, 3)), jnp.zeros(6), jnp.zeros(6), jnp.zeros(6),
                     jnp.zeros(6), jnp.zeros((6, 3)))
    cfg = PPOConfig(num_minibatches=4)
    opt_state = make_ppo_optimizer(cfg).init(params)
    with pytest.raises(ValueError, match="num_minibatches"):
        ppo_update(params, opt_state, 1e-3, batch, jax.random.PRNGKey(0), cfg)


# ----------------------------------------------------------------------------- learning


def test_ppo_learns_contextual_bandit(params):
    opt_state = make_ppo_optimizer(BANDIT_PPO).init(params)
    lr = jnp.float32(BANDIT_PPO.learning_rate)
    key = jax.random.PRNGKey(42)
    returns = []
    p = params
    for _ in range(40):
        key, sub = jax.random.split(key)
        p, opt_state, lr, mean_return, metrics = bandit_iteration(p, opt_state, lr, sub,
                                                                   BANDIT_PPO)
        returns.append(float(mean_return))
    assert bandit_iteration._cache_size() == 1  # one compilation for the whole run
    first, last = np.mean(returns[:3]), np.mean(returns[-3:])
    # Random policy (std 1, mean ~0): E[-||a - c||^2] = -(3 + 3 * 1/3) = -4.
    assert first < -3.0
    assert last > -1.0, (first, last, returns)
    assert np.isfinite(float(metrics["loss"]))
