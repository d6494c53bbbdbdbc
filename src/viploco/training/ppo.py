"""PPO for the expert actor and privileged critic: GAE, losses and the update step.

Everything is a pure function; ``ppo_update`` runs ``epochs x minibatches`` optimizer steps
with ``lax.scan`` and can be called from inside the trainer's single jitted iteration::

    advantages, returns = compute_gae(rewards, values, dones, last_value, cfg.gamma,
                                      cfg.gae_lambda, truncations)
    batch = PPOBatch(obs, actions, log_probs, values, advantages, returns, true_lin_vel)
    params, opt_state, lr, metrics = ppo_update(params, opt_state, lr, batch, key, cfg)

The learning-rate schedule follows legged_gym / rsl_rl's "adaptive" rule: before each
minibatch step the KL between the rollout policy and the current policy is estimated on that
minibatch; ``lr /= 1.5`` if ``kl > 2 * desired_kl``, ``lr *= 1.5`` if ``kl < desired_kl / 2``,
clamped to ``[min_lr, max_lr]``, and the step uses the new rate. Unlike rsl_rl (closed-form
Gaussian KL from stored means/stds) the KL is the low-variance sample estimate
``E[(r - 1) - log r]`` from the stored log-probs, so the batch needs no old means/stds.
The update's first minibatch step keeps the rate: its parameters are still the rollout's, so
its KL is 0 up to float noise and would always raise the rate ×1.5 (rsl_rl skips KL = 0).
"""

from __future__ import annotations

import dataclasses
from typing import Annotated

import jax
import jax.numpy as jnp
import optax
import tyro
from flax import struct

from viploco.enum_fields import coerce_enum
from viploco.precision import MatmulPrecision, matmul_scope
from viploco.training.networks import (
    ActorCriticParams,
    PolicyObs,
    actor_dist,
    critic_value,
    estimated_velocity,
)

Array = jax.Array


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters (paper / legged_gym defaults)."""

    clip_eps: float = 0.2
    gamma: float = 0.99
    gae_lambda: float = 0.95
    learning_rate: float = 1e-3
    """Initial Adam learning rate (adapted during training when ``adaptive_lr``)."""
    entropy_coef: float = 0.01
    value_loss_coef: float = 1.0
    clip_value_loss: bool = True
    num_epochs: int = 5
    num_minibatches: int = 4
    steps_per_env: int = 24
    """Rollout length T per env per iteration (used by the trainer)."""
    max_grad_norm: float = 1.0
    adaptive_lr: bool = True
    desired_kl: float = 0.01
    lr_factor: float = 1.5
    min_lr: float = 1e-5
    max_lr: float = 1e-2
    velocity_loss_coef: float = 1.0
    """Weight of the history encoder's base-velocity MSE."""
    normalize_advantages: bool = True
    """Normalise advantages over the whole rollout once per update (rsl_rl)."""
    matmul_precision: Annotated[MatmulPrecision, tyro.conf.EnumChoicesFromValues] = (
        MatmulPrecision.DEFAULT)
    """How the update's matrix products (the actor's and critic's forward and backward passes
    inside the PPO epochs) are computed; the rollout's are the backend default either way.
    ``bf16`` halves their tensor-core cost on a GPU but changes PPO's numerics (the first
    minibatch's ratio is no longer 1 to float32 rounding); an option to measure, not yet
    checked against the default's learning curve (experiments/bench/NOTES.md, session 40)."""

    def __post_init__(self) -> None:
        coerce_enum(self, "matmul_precision", MatmulPrecision)
        if not 0.0 < self.gamma <= 1.0 or not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError(f"PPOConfig needs 0 < gamma <= 1 and 0 <= gae_lambda <= 1, got "
                             f"gamma={self.gamma}, gae_lambda={self.gae_lambda}.")
        if self.num_epochs < 1 or self.num_minibatches < 1:
            raise ValueError("PPOConfig.num_epochs and num_minibatches must be >= 1.")
        if not self.min_lr <= self.learning_rate <= self.max_lr:
            raise ValueError(f"PPOConfig.learning_rate={self.learning_rate} must lie in "
                             f"[min_lr, max_lr] = [{self.min_lr}, {self.max_lr}].")


@struct.dataclass
class PPOBatch:
    """Training samples; all leaves share the leading batch dims: ``(T, B)`` or ``(N,)``."""

    obs: PolicyObs
    actions: Array
    """(..., na) actions taken (unclipped Gaussian samples)."""
    old_log_probs: Array
    """(...,) log-prob of ``actions`` under the rollout policy."""
    old_values: Array
    """(...,) critic values at rollout time."""
    advantages: Array
    """(...,) GAE advantages (normalised by ``ppo_update`` when configured)."""
    returns: Array
    """(...,) value targets = advantages + old values (before normalisation)."""
    true_lin_vel: Array
    """(..., 3) true base linear velocity [m/s], target of the velocity estimate."""


# ----------------------------------------------------------------------------- GAE


def compute_gae(
    rewards: Array,
    values: Array,
    dones: Array,
    last_value: Array,
    gamma: float,
    lam: float,
    truncations: Array | None = None,
) -> tuple[Array, Array]:
    """Generalised advantage estimation as a reverse ``lax.scan``.

    Args:
      rewards: (T, B) reward r_t received after action a_t.
      values: (T, B) critic value V(s_t).
      dones: (T, B) 1 where the episode ended after step t for ANY reason (termination or
        time-out); the env auto-resets, so ``values[t + 1]`` belongs to a new episode.
      last_value: (B,) V(s_T) of the observation after the last step.
      gamma, lam: discount and GAE lambda.
      truncations: optional (T, B) 1 where that end was a time-out (a step with
        ``truncations = 1`` counts as ended even if ``dones = 0``).

    Semantics, with ``d_t = max(dones_t, truncations_t)`` and ``V(s_T) = last_value``:
      * time-out: the final observation is lost to the auto-reset, so the episode is
        bootstrapped from its last value, ``r~_t = r_t + gamma * V(s_t) * truncations_t``
        (legged_gym / rsl_rl); a termination gets no bootstrap, ``r~_t = r_t``.
      * ``delta_t = r~_t + gamma * (1 - d_t) * V(s_{t+1}) - V(s_t)``
      * ``A_t = delta_t + gamma * lam * (1 - d_t) * A_{t+1}``, ``A_T = 0``
      * ``returns_t = A_t + V(s_t)``

    Returns:
      (advantages (T, B), returns (T, B)).
    """
    dones = dones.astype(values.dtype)
    if truncations is None:
        truncations = jnp.zeros_like(values)
    truncations = truncations.astype(values.dtype)
    ended = jnp.maximum(dones, truncations)
    rewards = rewards + gamma * values * truncations
    next_values = jnp.concatenate([values[1:], last_value[None]], axis=0)
    not_ended = 1.0 - ended
    deltas = rewards + gamma * not_ended * next_values - values

    def step(next_adv: Array, xs: tuple[Array, Array]) -> tuple[Array, Array]:
        delta, mask = xs
        adv = delta + gamma * lam * mask * next_adv
        return adv, adv

    _, advantages = jax.lax.scan(
        step, jnp.zeros_like(last_value), (deltas, not_ended), reverse=True
    )
    return advantages, advantages + values


# ----------------------------------------------------------------------------- loss


def ppo_loss(
    params: ActorCriticParams, batch: PPOBatch, cfg: PPOConfig
) -> tuple[Array, dict[str, Array]]:
    """PPO loss on one minibatch with leading dim (N,).

    ``loss = policy + value_loss_coef * value - entropy_coef * entropy
    + velocity_loss_coef * velocity_mse`` with the clipped surrogate
    ``policy = -mean(min(r A, clip(r, 1 - eps, 1 + eps) A))`` (``batch.advantages`` used as
    given) and, when ``clip_value_loss``, ``value = mean(max((V - R)^2, (V_clip - R)^2))``
    with ``V_clip = V_old + clip(V - V_old, -eps, eps)``.
    """
    dist = actor_dist(params, batch.obs)
    log_probs = dist.log_prob(batch.actions)
    log_ratio = log_probs - batch.old_log_probs
    ratio = jnp.exp(log_ratio)
    adv = batch.advantages
    unclipped = ratio * adv
    clipped = jnp.clip(ratio, 1.0 - cfg.clip_eps, 1.0 + cfg.clip_eps) * adv
    policy_loss = -jnp.mean(jnp.minimum(unclipped, clipped))

    values = critic_value(params, batch.obs)
    value_err = jnp.square(values - batch.returns)
    if cfg.clip_value_loss:
        values_clipped = batch.old_values + jnp.clip(
            values - batch.old_values, -cfg.clip_eps, cfg.clip_eps
        )
        value_err = jnp.maximum(value_err, jnp.square(values_clipped - batch.returns))
    value_loss = jnp.mean(value_err)

    entropy = jnp.mean(dist.entropy())
    velocity_loss = jnp.mean(
        jnp.square(estimated_velocity(params, batch.obs) - batch.true_lin_vel)
    )
    loss = (
        policy_loss
        + cfg.value_loss_coef * value_loss
        - cfg.entropy_coef * entropy
        + cfg.velocity_loss_coef * velocity_loss
    )
    metrics = {
        "loss": loss,
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": entropy,
        "velocity_loss": velocity_loss,
        "approx_kl": jax.lax.stop_gradient(jnp.mean((ratio - 1.0) - log_ratio)),
        "clip_fraction": jnp.mean((jnp.abs(ratio - 1.0) > cfg.clip_eps).astype(jnp.float32)),
    }
    return loss, metrics


# ----------------------------------------------------------------------------- update


def make_ppo_optimizer(cfg: PPOConfig) -> optax.GradientTransformation:
    """Global-norm clipping + Adam, with the learning rate injected as a hyper-parameter.

    The returned state has ``state.hyperparams["learning_rate"]``; ``ppo_update`` overwrites it
    with its ``lr`` argument before every step, so ``lr`` is the single source of truth.
    """

    def chain(learning_rate: float) -> optax.GradientTransformation:
        return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(learning_rate))

    return optax.inject_hyperparams(chain)(learning_rate=cfg.learning_rate)


def adapt_learning_rate(lr: Array, kl: Array, cfg: PPOConfig) -> Array:
    """legged_gym / rsl_rl adaptive rule (see the module docstring); identity if not adaptive."""
    if not cfg.adaptive_lr:
        return lr
    lr = jnp.where(kl > 2.0 * cfg.desired_kl, lr / cfg.lr_factor, lr)
    lr = jnp.where(kl < 0.5 * cfg.desired_kl, lr * cfg.lr_factor, lr)
    return jnp.clip(lr, cfg.min_lr, cfg.max_lr)


def explained_variance(values: Array, returns: Array) -> Array:
    """``1 - Var(returns - values) / Var(returns)`` (0 when the returns are constant)."""
    var_ret = jnp.var(returns)
    return jnp.where(var_ret > 0.0, 1.0 - jnp.var(returns - values) / var_ret, 0.0)


def _global_norm(tree) -> Array:
    return jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in jax.tree.leaves(tree)))


def _flatten_batch(batch: PPOBatch) -> PPOBatch:
    lead = batch.returns.shape
    n = 1
    for size in lead:
        n *= size
    return jax.tree.map(lambda x: x.reshape((n,) + x.shape[len(lead):]), batch)


def ppo_update(
    params: ActorCriticParams,
    opt_state: optax.OptState,
    lr: Array | float,
    rollout_batch: PPOBatch,
    key: Array,
    cfg: PPOConfig,
) -> tuple[ActorCriticParams, optax.OptState, Array, dict[str, Array]]:
    """``num_epochs`` passes over the rollout, each split into ``num_minibatches`` shuffled
    minibatches, one adaptive-lr Adam step per minibatch.

    Args:
      params: actor-critic parameters.
      opt_state: state of ``make_ppo_optimizer(cfg)``.
      lr: current learning rate, a float32 scalar array (e.g. ``jnp.float32(cfg.learning_rate)``
        on the first call: a Python float would retrace a jitted caller once the returned
        array is fed back).
      rollout_batch: ``PPOBatch`` with leading dims ``(T, B)`` or ``(N,)``; the number of
        samples must be divisible by ``cfg.num_minibatches``.
      key: PRNG key for the shuffles.
      cfg: PPO config.

    Returns:
      (params, opt_state, lr, metrics): metrics are means over all minibatch steps of the
      ``ppo_loss`` metrics, plus the final ``lr`` and the rollout's ``explained_variance``.
    """
    batch = _flatten_batch(rollout_batch)
    n = batch.returns.shape[0]
    if n % cfg.num_minibatches != 0:
        raise ValueError(
            f"ppo_update: {n} samples are not divisible by num_minibatches="
            f"{cfg.num_minibatches}; choose num_envs * steps_per_env as a multiple of it."
        )
    mb_size = n // cfg.num_minibatches
    expl_var = explained_variance(batch.old_values, batch.returns)
    if cfg.normalize_advantages:
        adv = batch.advantages
        batch = batch.replace(advantages=(adv - jnp.mean(adv)) / (jnp.std(adv) + 1e-8))

    optimizer = make_ppo_optimizer(cfg)
    grad_fn = jax.grad(ppo_loss, has_aux=True)

    def minibatch_step(carry, inp: tuple[PPOBatch, Array]):
        params, opt_state, lr = carry
        minibatch, first = inp
        with matmul_scope(cfg.matmul_precision):  # the loss's products and their gradients
            grads, metrics = grad_fn(params, minibatch, cfg)
        # the first step's KL compares the rollout policy with itself: no signal
        lr = jnp.where(first, lr, adapt_learning_rate(lr, metrics["approx_kl"], cfg))
        opt_state = opt_state._replace(
            hyperparams={**opt_state.hyperparams, "learning_rate": lr}
        )
        updates, opt_state = optimizer.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        metrics = dict(metrics, grad_norm=_global_norm(grads))
        return (params, opt_state, lr), metrics

    def epoch(carry, inp: tuple[Array, Array]):
        epoch_key, epoch_index = inp
        perm = jax.random.permutation(epoch_key, n)
        minibatches = jax.tree.map(
            lambda x: jnp.take(x, perm, axis=0).reshape(
                (cfg.num_minibatches, mb_size) + x.shape[1:]
            ),
            batch,
        )
        first = (epoch_index == 0) & (jnp.arange(cfg.num_minibatches) == 0)
        return jax.lax.scan(minibatch_step, carry, (minibatches, first))

    lr = jnp.asarray(lr, dtype=jnp.float32)
    (params, opt_state, lr), metrics = jax.lax.scan(
        epoch, (params, opt_state, lr),
        (jax.random.split(key, cfg.num_epochs), jnp.arange(cfg.num_epochs)),
    )
    metrics = jax.tree.map(jnp.mean, metrics)
    metrics["lr"] = lr
    metrics["explained_variance"] = expl_var
    return params, opt_state, lr, metrics
