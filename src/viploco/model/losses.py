"""Losses of the internal model: Eq. 2 (variational) and the TD-MPC2-style consistency ablation.

Time-major batches (T, B, ...), see :class:`viploco.model.state.ModelBatch`.
Each sequence starts from the learned initial state (``is_first[0]`` is forced).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from viploco.model.config import InternalModelConfig, Objective, check_compatible
from viploco.model.frames import com_targets
from viploco.model.latent import balanced_kl, categorical_entropy, symlog
from viploco.model.rssm import (
    decode_from_feature,
    feature,
    imagine_step_with_logp,
    observe_sequence,
    physical_params,
    policy_from_feature,
    reward_from_feature,
    value_from_feature,
)
from viploco.model.state import InternalModelParams, ModelBatch, ModelState, ObserveStats

Array = jax.Array


def latent_mse(probs: Array, targets: Array) -> Array:
    """TD-MPC2's consistency error: the squared error averaged over every entry of the
    latent (all stoch x classes probabilities, as ``F.mse_loss`` over its latent vector),
    so that its coefficient (20) keeps TD-MPC2's scale: (..., stoch, classes) -> (...)."""
    return jnp.mean((probs - targets) ** 2, axis=(-2, -1))


def masked_mean(values: Array, mask: Array) -> Array:
    """Mean of ``values`` over entries where ``mask`` (same shape) is True; 0 if none."""
    mask = mask.astype(values.dtype)
    return jnp.sum(values * mask) / jnp.maximum(jnp.sum(mask), 1.0)


def target_variance(target: Array, mask: Array, floor: float) -> Array:
    """Per-entry variance of ``target`` (..., D) over the samples where ``mask`` (...) is
    True, at least ``floor``, without gradient: (D,)."""
    w = mask.astype(target.dtype)[..., None]
    n = jnp.maximum(jnp.sum(w), 1.0)
    axes = tuple(range(target.ndim - 1))
    mean = jnp.sum(target * w, axes) / n
    var = jnp.sum(w * (target - mean) ** 2, axes) / n
    return jax.lax.stop_gradient(jnp.maximum(var, floor))


def shift_time(a: Array, k: int, fill: float | bool = 0) -> Array:
    """a[t + k] along axis 0, padded with ``fill`` beyond the end: (T, ...) -> (T, ...)."""
    if k == 0:
        return a
    pad = jnp.full((k,) + a.shape[1:], fill, a.dtype)
    return jnp.concatenate([a[k:], pad], axis=0)


def rollout_mask(is_first: Array, horizon: int) -> Array:
    """(K + 1, T, B) bool: entry [k, t] is True iff steps t+1..t+k exist in the sequence
    and none of them starts an episode (so an open-loop rollout of k steps from t is
    comparable with the posterior at t + k). Entry [0] is all True."""
    valid = [jnp.ones(is_first.shape, bool)]
    for k in range(1, horizon + 1):
        valid.append(valid[-1] & shift_time(~is_first.astype(bool), k, False))
    return jnp.stack(valid)


def _resolve(params: InternalModelParams, cfg: InternalModelConfig | None
             ) -> InternalModelConfig:
    if cfg is None:
        return params.cfg
    check_compatible(params.cfg, cfg)
    return cfg


def _consistency_terms(
    params: InternalModelParams,
    post: ModelState,
    stats: ObserveStats,
    batch: ModelBatch,
    is_first: Array,
    key: Array,
    cfg: InternalModelConfig,
) -> tuple[Array, Array, Array]:
    """TD-MPC2-style terms over open-loop prior rollouts started at every posterior state.

    From each posterior state y_t, roll the prior k = 1..K steps with the recorded
    actions a_{t..t+k-1} (K = consistency_horizon) and compare the predicted latent
    (prior class probabilities, a grouped softmax like TD-MPC2's SimNorm) with the
    stop-gradient posterior probabilities at t + k: squared distance summed over
    classes, averaged over latents, weight rho**(k-1). Reward and value NLL are
    taken on the rollout states k = 0..K-1 (k = 0: the posterior) with weight
    rho**k. Pairs that cross an episode start or the sequence end are masked.
    Each weighted sum is divided by K (as TD-MPC2 does).

    Returns:
      (consistency, reward_nll, value_nll), scalars.
    """
    t_len, batch_size = is_first.shape
    n = t_len * batch_size
    horizon, rho = cfg.consistency_horizon, cfg.consistency_rho

    def flat(a: Array) -> Array:
        return a.reshape((n,) + a.shape[2:])

    def stack_shifted(a: Array, ks: range, fill: float | bool = 0) -> Array:
        """(T, B, ...) -> (len(ks), T*B, ...) with entry [i] = a[t + ks[i]]."""
        return jnp.stack([flat(shift_time(a, k, fill)) for k in ks])

    valid = rollout_mask(is_first, horizon).reshape(horizon + 1, n).astype(jnp.float32)

    def weighted_mean(terms: Array, mask: Array) -> Array:
        """sum_i rho**i * masked_mean(terms[i]) / K for terms, mask (K, N)."""
        per_step = jnp.sum(terms * mask, -1) / jnp.maximum(jnp.sum(mask, -1), 1.0)
        return jnp.sum(rho ** jnp.arange(horizon, dtype=jnp.float32) * per_step) / horizon

    # open-loop prior rollout from every posterior state
    start = jax.tree.map(flat, post)

    def body(state: ModelState, inp: tuple[Array, Array]) -> tuple[ModelState, Any]:
        action, k = inp
        state, logp = imagine_step_with_logp(params, state, action, k)
        return state, (state, logp)

    actions = stack_shifted(batch.action, range(horizon))  # a_{t+k-1}, k = 1..K
    _, (rolled, logps) = jax.lax.scan(body, start, (actions, jax.random.split(key, horizon)))

    target = jax.lax.stop_gradient(jnp.exp(stats.post_logp))
    targets = stack_shifted(target, range(1, horizon + 1))  # (K, N, stoch, classes)
    sq = latent_mse(jnp.exp(logps), targets)  # (K, N)
    consistency = weighted_mean(sq, valid[1:])

    # reward / value on rollout states k = 0..K-1
    states = jax.tree.map(lambda s0, r: jnp.concatenate([s0[None], r[:-1]], 0), start, rolled)
    feat = feature(states)  # (K, N, F)
    r_nll = -reward_from_feature(params, feat, actions).log_prob(
        stack_shifted(batch.reward, range(horizon)))
    v_nll = -value_from_feature(params, feat).log_prob(
        stack_shifted(batch.value_target, range(horizon)))
    return consistency, weighted_mean(r_nll, valid[:-1]), weighted_mean(v_nll, valid[:-1])


def model_loss(
    params: InternalModelParams,
    batch: ModelBatch,
    key: Array,
    cfg: InternalModelConfig | None = None,
) -> tuple[Array, dict[str, Array]]:
    """Internal-model loss, averaged over (T, B).

    Variational (paper Eq. 2): reward NLL + value NLL + kl_scale * (kl_dyn * dyn +
    kl_rep * rep) (free bits) + cloning NLL + CoM MSE (posterior at t, prior at
    t from the posterior at t-1) + reconstruction (symlog-MSE proprio summed over
    P, MSE depth summed over pixels). Consistency: TD-MPC2 latent consistency +
    reward/value NLL on open-loop rollouts (see ``_consistency_terms``) + the same
    cloning and CoM terms; no KL, no reconstruction.

    Args:
      params: model parameters.
      batch: time-major sequences.
      key: PRNG key.
      cfg: loss config (None: ``params.cfg``); may differ from ``params.cfg`` only in
        loss / optimiser fields.
    Returns:
      (loss, metrics) with every term under ``model/<name>``.
    """
    cfg = _resolve(params, cfg)
    is_first = batch.is_first.astype(bool).at[0].set(True)
    prev_action = jnp.concatenate([jnp.zeros_like(batch.action[:1]), batch.action[:-1]], 0)
    k_obs, k_roll = jax.random.split(key)
    post, prior, stats = observe_sequence(
        params, prev_action, batch.proprio, batch.depth, is_first, k_obs)
    feat = feature(post)

    post_target, prior_target, prior_mask = com_targets(
        batch.com_state, is_first, cfg.heading_frame, params.dims.unbounded_joints)
    post_sq = (post.x - post_target) ** 2
    prior_sq = (prior.x - prior_target) ** 2
    ones = jnp.ones(post_sq.shape[:-1], bool)
    post_fvu = jnp.mean(post_sq / target_variance(post_target, ones, cfg.com_variance_floor))
    prior_fvu = masked_mean(jnp.mean(
        prior_sq / target_variance(prior_target, prior_mask, cfg.com_variance_floor), -1),
        prior_mask)
    com_post = jnp.mean(post_sq)
    com_prior = masked_mean(jnp.mean(prior_sq, axis=-1), prior_mask)
    cloning = -jnp.mean(policy_from_feature(params, feat).log_prob(batch.expert_action))
    dyn, rep, kl = balanced_kl(stats.post_logp, stats.prior_logp, cfg.free_bits)
    mass, inertia = physical_params(params)

    metrics = {
        "model/cloning_nll": cloning,
        "model/com_post_mse": com_post,
        "model/com_prior_mse": com_prior,
        "model/com_post_fvu": post_fvu,
        "model/com_prior_fvu": prior_fvu,
        "model/kl": jnp.mean(kl),
        "model/kl_dyn": jnp.mean(dyn),
        "model/kl_rep": jnp.mean(rep),
        "model/post_entropy": jnp.mean(categorical_entropy(stats.post_logp)),
        "model/prior_entropy": jnp.mean(categorical_entropy(stats.prior_logp)),
        "model/mass": mass,
        "model/inertia": jnp.mean(inertia),
    }
    com_terms = (post_fvu, prior_fvu) if cfg.com_loss_normalized else (com_post, com_prior)
    loss = (cfg.cloning_scale * cloning + cfg.com_post_scale * com_terms[0]
            + cfg.com_prior_scale * com_terms[1])

    if cfg.objective is Objective.VARIATIONAL:
        reward_nll = -jnp.mean(
            reward_from_feature(params, feat, batch.action).log_prob(batch.reward))
        value_nll = -jnp.mean(value_from_feature(params, feat).log_prob(batch.value_target))
        proprio_pred, depth_pred = decode_from_feature(params, feat)
        recon_proprio = jnp.mean(jnp.sum((proprio_pred - symlog(batch.proprio)) ** 2, -1))
        recon_depth = jnp.mean(jnp.sum((depth_pred - batch.depth) ** 2, axis=(-2, -1)))
        kl_loss = cfg.kl_dyn * jnp.mean(dyn) + cfg.kl_rep * jnp.mean(rep)
        loss = loss + (cfg.reward_scale * reward_nll + cfg.value_scale * value_nll
                       + cfg.kl_scale * kl_loss + cfg.recon_proprio_scale * recon_proprio
                       + cfg.recon_depth_scale * recon_depth)
        metrics.update({
            "model/reward_nll": reward_nll,
            "model/value_nll": value_nll,
            "model/kl_loss": kl_loss,
            "model/recon_proprio": recon_proprio,
            "model/recon_depth": recon_depth,
        })
    elif cfg.objective is Objective.CONSISTENCY:
        consistency, reward_nll, value_nll = _consistency_terms(
            params, post, stats, batch, is_first, k_roll, cfg)
        loss = loss + (cfg.consistency_scale * consistency
                       + cfg.consistency_reward_scale * reward_nll
                       + cfg.consistency_value_scale * value_nll)
        metrics.update({
            "model/consistency": consistency,
            "model/reward_nll": reward_nll,
            "model/value_nll": value_nll,
        })
    else:  # pragma: no cover - the config validates the enum
        raise ValueError(f"Unknown objective {cfg.objective!r}.")
    metrics["model/loss"] = loss
    return loss, metrics
