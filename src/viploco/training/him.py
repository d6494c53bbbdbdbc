"""HIM-Loco's hybrid internal model: the blind baseline's state estimator (method_numbers).

The estimator replaces the PPO-trained history encoder of the expert actor
(``NetworkConfig.history_encoder = HistoryEncoderKind.HIM``)::

    history (T, P) --flatten--> encoder [128, 64] --> v_hat (3) | z (16, unit norm)
    next frame (P)  ----------> target  [128, 64] --> z_t (16, unit norm)
    actor input: [current frame (P) | sg(v_hat, z) (19) | command (3) (| wm feature)]

It is trained by its own optimiser (Adam, global-norm clip 10), never by the PPO loss
(its outputs are detached before the actor):

* velocity: MSE of ``v_hat`` against the true base linear velocity of the *next* policy
  step [m/s];
* contrastive (SwAV-style): the unit-norm source code ``z`` of the history and the target
  code ``z_t`` of the next proprio frame are scored against 32 unit-norm prototypes; a
  Sinkhorn–Knopp balancing (ε 0.05, 3 iterations) of each side's scores gives soft
  assignments ``q``; the loss swaps them:
  ``-0.5 · mean(q_s · log softmax(s_t / τ) + q_t · log softmax(s_s / τ))`` with τ = 3.

The prototypes are normalised inside the loss (the public code renormalises the stored
weights before each step: the same scores, a slightly different gradient).
Transitions whose episode ended at that step are left out of both losses (their "next"
observation is the new episode's first one). The parameters live in the actor-critic
pytree (``ActorCriticParams.history_encoder``) so evaluation and export need nothing extra;
PPO's gradient with respect to them is exactly zero, so PPO's Adam leaves them unchanged.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax
from flax import struct

from viploco.training.mlp import MLP, check_layer_sizes

Array = jax.Array

VELOCITY_DIM = 3  # estimated base linear velocity (x, y, z) [m/s]


@dataclasses.dataclass(frozen=True)
class HIMConfig:
    """Sizes and optimiser of the HIM-Loco estimator (defaults: method_numbers.md)."""

    encoder_hidden: tuple[int, ...] = (128, 64)
    """Hidden layers of the history encoder (flattened history -> v_hat | z)."""
    latent_dim: int = 16
    """Size of the unit-norm latent ``z`` (the estimator's output is 3 + latent_dim)."""
    target_hidden: tuple[int, ...] = (128, 64)
    """Hidden layers of the target encoder (next proprio frame -> z_t)."""
    prototypes: int = 32
    """Number of unit-norm prototypes the codes are assigned to."""
    temperature: float = 3.0
    """Softmax temperature of the predicted assignments."""
    sinkhorn_eps: float = 0.05
    """Entropic regularisation of the Sinkhorn–Knopp targets."""
    sinkhorn_iters: int = 3
    """Sinkhorn–Knopp iterations."""
    learning_rate: float | None = None
    """Adam step size; None: the PPO's current (adaptive) rate at every update, as the
    public HIM-Loco code passes it (its initial value is PPOConfig.learning_rate)."""
    max_grad_norm: float = 10.0

    def __post_init__(self) -> None:
        check_layer_sizes(self, "encoder_hidden", "target_hidden")
        if self.latent_dim < 1 or self.prototypes < 2 or self.sinkhorn_iters < 1:
            raise ValueError("HIMConfig: latent_dim must be >= 1, prototypes >= 2 and "
                             "sinkhorn_iters >= 1")
        if self.temperature <= 0 or self.sinkhorn_eps <= 0 or self.max_grad_norm <= 0:
            raise ValueError("HIMConfig: temperature, sinkhorn_eps and max_grad_norm must be > 0")
        if self.learning_rate is not None and self.learning_rate <= 0:
            raise ValueError(f"HIMConfig.learning_rate must be > 0 or None, "
                             f"got {self.learning_rate}")

    @property
    def out_dim(self) -> int:
        """Estimator output: estimated velocity (3) + latent."""
        return VELOCITY_DIM + self.latent_dim


def small_him_config() -> HIMConfig:
    """Narrow layers for CPU tests and smoke runs (same structure)."""
    return HIMConfig(encoder_hidden=(16,), latent_dim=4, target_hidden=(16,), prototypes=8)


def _unit(x: Array) -> Array:
    # torch.nn.functional.normalize: x / max(|x|, 1e-12)
    return x / jnp.maximum(jnp.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


def init_him(key: Array, cfg: HIMConfig, history_len: int, frame_dim: int) -> dict:
    """Parameters ``{"encoder", "target", "prototypes" (K, latent)}`` from one key."""
    k_enc, k_tar, k_proto = jax.random.split(key, 3)
    enc = MLP(cfg.encoder_hidden, cfg.out_dim).init(
        k_enc, jnp.zeros((1, history_len * frame_dim)))
    tar = MLP(cfg.target_hidden, cfg.latent_dim).init(k_tar, jnp.zeros((1, frame_dim)))
    # torch.nn.Embedding's initialisation: standard normal rows
    proto = jax.random.normal(k_proto, (cfg.prototypes, cfg.latent_dim))
    return {"encoder": enc, "target": tar, "prototypes": proto}


def encode(params: dict, cfg: HIMConfig, history: Array) -> tuple[Array, Array]:
    """(..., T, P) normalised history -> (estimated velocity (..., 3) [m/s], unit z (..., L))."""
    flat = history.reshape(history.shape[:-2] + (-1,))
    out = MLP(cfg.encoder_hidden, cfg.out_dim).apply(params["encoder"], flat)
    return out[..., :VELOCITY_DIM], _unit(out[..., VELOCITY_DIM:])


def estimate(params: dict, cfg: HIMConfig, history: Array) -> Array:
    """The actor's input from the estimator: ``sg([v_hat, z])``, (..., 3 + latent)."""
    vel, z = encode(params, cfg, history)
    return jax.lax.stop_gradient(jnp.concatenate([vel, z], axis=-1))


def sinkhorn(scores: Array, eps: float, iters: int, weights: Array | None = None) -> Array:
    """Balanced soft assignments of N samples to K prototypes, (N, K), each row summing to 1.

    Sinkhorn–Knopp on ``exp(scores / eps)``: alternately every prototype gets total mass 1/K
    and every sample 1/N (``weights`` (N,) in {0, 1} leaves masked samples out: their rows
    are 0 and the rest are balanced among themselves). Computed in log space (scores / 0.05
    reach ±20, exp overflows nothing there, but a masked row must not produce 0/0).
    """
    n, k = scores.shape
    w = jnp.ones((n,), scores.dtype) if weights is None else weights.astype(scores.dtype)
    count = jnp.maximum(jnp.sum(w), 1.0)
    logq = scores / eps
    logq = jnp.where(w[:, None] > 0, logq, -jnp.inf)
    logq = logq - jax.nn.logsumexp(logq)
    for _ in range(iters):
        # each prototype (column) to mass 1/K
        logq = logq - jax.nn.logsumexp(logq, axis=0, keepdims=True) - jnp.log(float(k))
        # each (kept) sample (row) to mass 1/count
        row = jax.nn.logsumexp(logq, axis=1, keepdims=True)
        logq = jnp.where(w[:, None] > 0, logq - row - jnp.log(count), -jnp.inf)
    return jnp.exp(logq) * count


@struct.dataclass
class HIMBatch:
    """Transitions for the estimator update, leading dim (N,)."""

    history: Array
    """(N, T, P) normalised proprio history at step t (what the actor saw)."""
    next_frame: Array
    """(N, P) normalised proprio frame of step t + 1."""
    next_velocity: Array
    """(N, 3) true base linear velocity at step t + 1 [m/s] (body frame)."""
    valid: Array
    """(N,) bool: step t did not end its episode (t + 1 belongs to the same one)."""


def next_step_batch(history: Array, velocity: Array, ended: Array, last_frame: Array,
                    last_velocity: Array) -> HIMBatch:
    """The estimator's transitions of a rollout, time-major.

    Args:
      history: (T, B, Th, P) normalised histories the actor saw at steps 0..T-1.
      velocity: (T, B, 3) true base linear velocity at those steps [m/s].
      ended: (T, B) bool, step t ended its episode (terminated or timed out).
      last_frame: (B, P) normalised proprio frame after the rollout (step T).
      last_velocity: (B, 3) true velocity after the rollout.
    """
    next_frame = jnp.concatenate([history[1:, :, -1], last_frame[None]], axis=0)
    next_velocity = jnp.concatenate([velocity[1:], last_velocity[None]], axis=0)
    return HIMBatch(history=history, next_frame=next_frame, next_velocity=next_velocity,
                    valid=~ended)


def him_loss(params: dict, batch: HIMBatch, cfg: HIMConfig) -> tuple[Array, dict[str, Array]]:
    """Velocity MSE + swapped-assignment loss on one minibatch (invalid rows left out)."""
    w = batch.valid.astype(jnp.float32)
    count = jnp.maximum(jnp.sum(w), 1.0)
    vel, z_s = encode(params, cfg, batch.history)
    z_t = _unit(MLP(cfg.target_hidden, cfg.latent_dim).apply(params["target"], batch.next_frame))
    proto = _unit(params["prototypes"])
    s_s, s_t = z_s @ proto.T, z_t @ proto.T
    q_s = jax.lax.stop_gradient(sinkhorn(s_s, cfg.sinkhorn_eps, cfg.sinkhorn_iters, w))
    q_t = jax.lax.stop_gradient(sinkhorn(s_t, cfg.sinkhorn_eps, cfg.sinkhorn_iters, w))
    log_p_s = jax.nn.log_softmax(s_s / cfg.temperature, axis=-1)
    log_p_t = jax.nn.log_softmax(s_t / cfg.temperature, axis=-1)
    # mean over the kept (sample, prototype) entries, as torch's .mean() over N x K
    swap = -0.5 * jnp.sum(w[:, None] * (q_s * log_p_t + q_t * log_p_s)) / (count * cfg.prototypes)
    vel_err = jnp.sum(w[:, None] * jnp.square(vel - batch.next_velocity)) / (count * VELOCITY_DIM)
    loss = vel_err + swap
    return loss, {"him/velocity_loss": vel_err, "him/swap_loss": swap,
                  "him/valid_fraction": jnp.mean(w)}


def make_him_optimizer(cfg: HIMConfig, initial_lr: float) -> optax.GradientTransformation:
    """Global-norm clip + Adam with the step size injected (``him_update`` sets it)."""
    lr = initial_lr if cfg.learning_rate is None else cfg.learning_rate

    def chain(learning_rate: float) -> optax.GradientTransformation:
        return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm),
                           optax.adam(learning_rate))

    return optax.inject_hyperparams(chain)(learning_rate=lr)


def him_update(params: dict, opt_state: optax.OptState, batch: HIMBatch, key: Array,
               cfg: HIMConfig, ppo_lr: Array, num_epochs: int, num_minibatches: int
               ) -> tuple[dict, optax.OptState, dict[str, Array]]:
    """``num_epochs`` shuffled passes of ``num_minibatches`` Adam steps (the PPO's schedule).

    ``batch`` has leading dims (T, B) or (N,); N must be divisible by ``num_minibatches``.
    The step size is ``cfg.learning_rate`` or, when None, ``ppo_lr`` (the PPO's rate after its
    update; the public code hands the estimator the PPO's rate of each minibatch).
    """
    lead = batch.valid.ndim  # 1: (N,), 2: (T, B)
    flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[lead:]), batch)
    n = flat.valid.shape[0]
    if n % num_minibatches:
        raise ValueError(f"him_update: {n} samples are not divisible by num_minibatches="
                         f"{num_minibatches}")
    mb = n // num_minibatches
    lr = jnp.asarray(ppo_lr if cfg.learning_rate is None else cfg.learning_rate, jnp.float32)
    opt_state = opt_state._replace(hyperparams={**opt_state.hyperparams, "learning_rate": lr})
    optimizer = make_him_optimizer(cfg, 1.0)  # the step size comes from opt_state (set above)
    grad_fn = jax.grad(him_loss, has_aux=True)

    def step(carry, minibatch):
        p, o = carry
        grads, met = grad_fn(p, minibatch, cfg)
        updates, o = optimizer.update(grads, o, p)
        return (optax.apply_updates(p, updates), o), met

    def epoch(carry, k):
        perm = jax.random.permutation(k, n)
        mbs = jax.tree.map(lambda x: jnp.take(x, perm, axis=0).reshape(
            (num_minibatches, mb) + x.shape[1:]), flat)
        return jax.lax.scan(step, carry, mbs)

    (params, opt_state), mets = jax.lax.scan(epoch, (params, opt_state),
                                             jax.random.split(key, num_epochs))
    return params, opt_state, jax.tree.map(jnp.mean, mets)
