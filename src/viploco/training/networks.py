"""Asymmetric actor-critic networks of the expert policy (paper Sec. II-C).

Data flow (per env, 50 Hz)::

    history (5, P) --flatten--> HistoryEncoder [256, 128] --> 35 = latent (32) | est. lin vel (3)
    model_feature (h, X) --sg--> WorldModelFeature [64, 64] --> 32       (actor's own copy)
    Actor  [256, 128, 64]: [encoder 35 | command 3 | wm 32]          --> mean (na); log-std (na,)
    model_feature (h, X) --sg--> WorldModelFeature [64, 64] --> 32       (critic's own copy)
    Critic [512, 256, 128]: [privileged | scan 187 | wm 32 (| proprio)] --> V (1)

``model_feature`` is the internal model's deterministic state ``h`` concatenated with the
``H`` imagined kinodynamic states ``X`` (Alg. 1). It is passed through
``jax.lax.stop_gradient`` inside both the actor and the critic (the paper's ``sg(h, X)``) so
that PPO can never update the internal model, even if the caller forgot to detach it.

The history encoder is trained end to end by the PPO loss plus the auxiliary
velocity-estimation MSE (see ``ppo.py``); its velocity slice is exposed by
``estimated_velocity``. With ``history_encoder = HistoryEncoderKind.HIM`` (the HIM-Loco
baseline) the actor reads ``[current frame | sg(v_hat, z) | command (| wm)]`` instead, from
the estimator of ``viploco.training.him``, which its own optimiser trains.

Parameters are an ``ActorCriticParams`` pytree that carries its ``NetworkConfig`` and
``ObsDims`` as static (non-leaf) metadata, so the public functions ``actor_dist`` /
``critic_value`` / ``estimated_velocity`` need only ``(params, obs)`` and are directly usable
under ``jit`` / ``vmap`` / ``grad`` and with optax.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
from typing import Annotated

import distrax
import flax.linen as nn
import jax
import jax.numpy as jnp
import tyro
from flax import struct

from viploco.training import him
from viploco.training.him import VELOCITY_DIM
from viploco.training.mlp import MLP, check_layer_sizes

Array = jax.Array

COMMAND_DIM = 3  # (v_x [m/s], v_y [m/s], yaw rate [rad/s])
NUM_SCAN_DOTS = 187  # 17 x 11 height samples


class HistoryEncoderKind(enum.Enum):
    """How the expert actor reads its proprio history."""

    PPO = "ppo"
    """An MLP trained end to end by the PPO loss plus the velocity MSE (VIP-Loco, WMP)."""
    HIM = "him"
    """HIM-Loco's estimator (``viploco.training.him``), trained by its own loss and detached:
    the actor reads the current frame and sg(v_hat, z)."""


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """Sizes of the expert actor, privileged critic and their encoders."""

    history_hidden: tuple[int, ...] = (256, 128)
    """Hidden layers of the proprioceptive-history encoder."""
    history_latent_dim: int = 32
    """Latent part of the history-encoder output (the other 3 are the estimated velocity)."""
    model_feature_hidden: tuple[int, ...] = (64, 64)
    """Hidden layers of the world-model feature MLP applied to (h, X)."""
    model_feature_out: int = 32
    """Output size of the world-model feature MLP."""
    actor_hidden: tuple[int, ...] = (256, 128, 64)
    critic_hidden: tuple[int, ...] = (512, 256, 128)
    init_std: float = 1.0
    """Initial action standard deviation (state-independent, learned as log-std)."""
    use_model_feature: bool = True
    """False: neither actor nor critic reads the internal model (blind baselines)."""
    history_encoder: Annotated[HistoryEncoderKind, tyro.conf.EnumChoicesFromValues] = (
        HistoryEncoderKind.PPO)
    """ppo: the history MLP trained by the PPO loss (VIP-Loco, WMP); him: HIM-Loco's
    estimator, trained by its own velocity and contrastive losses, detached from PPO."""
    him: him.HIMConfig = him.HIMConfig()
    """The HIM-Loco estimator's sizes (used when history_encoder is HIM)."""
    critic_uses_proprio: bool = True
    """Also feed the latest proprio frame ``history[:, -1]`` to the critic. The paper's
    privileged observation "consists of proprioceptive terms and some extra terms"; the env's
    ``privileged`` slot holds only the extra terms, so this flag adds the proprio part."""

    def __post_init__(self) -> None:
        if self.init_std <= 0.0:
            raise ValueError(f"NetworkConfig.init_std must be > 0, got {self.init_std}.")
        check_layer_sizes(self, "history_hidden", "model_feature_hidden", "actor_hidden",
                          "critic_hidden")

    @property
    def history_out(self) -> int:
        """History-encoder output size: latent + estimated base velocity (32 + 3 = 35)."""
        return self.history_latent_dim + VELOCITY_DIM

    def history_feature_dim(self, frame_dim: int) -> int:
        """What the actor gets from the history: the PPO encoder's output (35), or with HIM
        the current frame plus sg(v_hat, z) (P + 19)."""
        if self.history_encoder is HistoryEncoderKind.HIM:
            return frame_dim + self.him.out_dim
        return self.history_out


def small_network_config(use_model_feature: bool = True) -> NetworkConfig:
    """A small preset for CPU tests and smoke runs (same structure, narrow layers)."""
    return NetworkConfig(
        him=him.small_him_config(),
        history_hidden=(32,),
        history_latent_dim=8,
        model_feature_hidden=(16,),
        model_feature_out=8,
        actor_hidden=(32, 32),
        critic_hidden=(32, 32),
        use_model_feature=use_model_feature,
    )


@dataclasses.dataclass(frozen=True)
class ObsDims:
    """Input sizes of the networks (per env)."""

    proprio: int
    """P_hist: size of one proprio frame of the history."""
    privileged: int
    """D_priv: size of the privileged observation."""
    action: int
    """na: action size."""
    model_feature: int
    """Size of the internal-model feature (h, X); 0 when no internal model is used."""
    history_len: int = 5
    scan: int = NUM_SCAN_DOTS
    command: int = COMMAND_DIM

    def __post_init__(self) -> None:
        for name in ("proprio", "privileged", "action", "history_len", "scan", "command"):
            if getattr(self, name) <= 0:
                raise ValueError(f"ObsDims.{name} must be > 0, got {getattr(self, name)}.")
        if self.model_feature < 0:
            raise ValueError(f"ObsDims.model_feature must be >= 0, got {self.model_feature}.")


def model_feature_dim(com_state_dim: int, deter_dim: int = 512, horizon: int = 5) -> int:
    """Size of (h, X): ``deter_dim + horizon * com_state_dim`` (Go1: 512 + 5 * 36 = 692)."""
    return deter_dim + horizon * com_state_dim


@struct.dataclass
class PolicyObs:
    """Network inputs for a batch of ``B`` envs (already normalised by the caller)."""

    history: Array
    """(B, history_len, P_hist) proprio history, oldest first."""
    command: Array
    """(B, 3) velocity command."""
    model_feature: Array
    """(B, model_feature_dim) internal-model feature (h, X); stop-gradient is re-applied inside
    the networks. Ignored (any shape, e.g. (B, 0)) when ``use_model_feature`` is False."""
    privileged: Array
    """(B, D_priv) privileged observation (critic only)."""
    scan: Array
    """(B, 187) scan dots (critic only)."""


# ----------------------------------------------------------------------------- modules


class HistoryEncoder(nn.Module):
    """(B, T, P) proprio history -> (B, latent + 3): latent features and estimated lin vel."""

    cfg: NetworkConfig

    @nn.compact
    def __call__(self, history: Array) -> Array:
        flat = history.reshape(history.shape[:-2] + (-1,))
        return MLP(self.cfg.history_hidden, self.cfg.history_out)(flat)


class WorldModelFeature(nn.Module):
    """(B, model_feature_dim) feature (h, X) -> (B, model_feature_out); applies stop-gradient."""

    cfg: NetworkConfig

    @nn.compact
    def __call__(self, model_feature: Array) -> Array:
        feature = jax.lax.stop_gradient(model_feature)
        return MLP(self.cfg.model_feature_hidden, self.cfg.model_feature_out)(feature)


class Actor(nn.Module):
    """Concatenated actor input -> (action mean (B, na), log-std (na,))."""

    cfg: NetworkConfig
    action_dim: int

    @nn.compact
    def __call__(self, x: Array) -> tuple[Array, Array]:
        mean = MLP(self.cfg.actor_hidden, self.action_dim, out_scale=0.01)(x)
        log_std = self.param(
            "log_std", nn.initializers.constant(math.log(self.cfg.init_std)), (self.action_dim,)
        )
        return mean, log_std


class Critic(nn.Module):
    """Concatenated critic input -> value (B,)."""

    cfg: NetworkConfig

    @nn.compact
    def __call__(self, x: Array) -> Array:
        return MLP(self.cfg.critic_hidden, 1, out_scale=1.0)(x)[..., 0]


# ----------------------------------------------------------------------------- params


@struct.dataclass
class ActorCriticParams:
    """Parameters of all expert-policy networks; ``cfg`` and ``dims`` are static metadata."""

    history_encoder: dict
    """The PPO-trained history MLP, or with ``HistoryEncoderKind.HIM`` the HIM estimator
    (encoder, target, prototypes), which only ``viploco.training.him`` updates."""
    actor: dict
    critic: dict
    actor_model_feature: dict | None
    """None when ``cfg.use_model_feature`` is False."""
    critic_model_feature: dict | None
    """The critic's own world-model feature MLP; None when ``cfg.use_model_feature`` is False."""
    cfg: NetworkConfig = struct.field(pytree_node=False)
    dims: ObsDims = struct.field(pytree_node=False)


def _actor_in_dim(cfg: NetworkConfig, dims: ObsDims) -> int:
    return (cfg.history_feature_dim(dims.proprio) + COMMAND_DIM
            + (cfg.model_feature_out if cfg.use_model_feature else 0))


def _critic_in_dim(cfg: NetworkConfig, dims: ObsDims) -> int:
    size = dims.privileged + dims.scan
    size += cfg.model_feature_out if cfg.use_model_feature else 0
    size += dims.proprio if cfg.critic_uses_proprio else 0
    return size


def init_actor_critic(key: Array, cfg: NetworkConfig, dims: ObsDims) -> ActorCriticParams:
    """Initialise all expert-policy networks from one PRNG key."""
    if cfg.use_model_feature and dims.model_feature <= 0:
        raise ValueError(
            "NetworkConfig.use_model_feature is True but ObsDims.model_feature is 0: pass the "
            "internal-model feature size (see model_feature_dim) or set use_model_feature=False."
        )
    if dims.command != COMMAND_DIM:
        raise ValueError(f"ObsDims.command must be {COMMAND_DIM}, got {dims.command}.")
    return _init_actor_critic(key, cfg, dims)


@functools.partial(jax.jit, static_argnums=(1, 2))  # one compile per (cfg, dims), cached
def _init_actor_critic(key: Array, cfg: NetworkConfig, dims: ObsDims) -> ActorCriticParams:
    # Jitted: run op by op, flax's initialisers dispatch ~100 small ops (10.5 s cold on a
    # 2-core CPU for the smoke networks, 6.1 s jitted: experiments/bench/ac_init_bench.py);
    # the values are bitwise the same.
    k_hist, k_actor, k_critic, k_amf, k_cmf = jax.random.split(key, 5)
    if cfg.history_encoder is HistoryEncoderKind.HIM:
        history_params = him.init_him(k_hist, cfg.him, dims.history_len, dims.proprio)
    else:
        history = jnp.zeros((1, dims.history_len, dims.proprio))
        history_params = HistoryEncoder(cfg).init(k_hist, history)
    actor_params = Actor(cfg, dims.action).init(
        k_actor, jnp.zeros((1, _actor_in_dim(cfg, dims))))
    critic_params = Critic(cfg).init(k_critic, jnp.zeros((1, _critic_in_dim(cfg, dims))))
    actor_mf = critic_mf = None
    if cfg.use_model_feature:
        feature = jnp.zeros((1, dims.model_feature))
        actor_mf = WorldModelFeature(cfg).init(k_amf, feature)
        critic_mf = WorldModelFeature(cfg).init(k_cmf, feature)
    return ActorCriticParams(
        history_encoder=history_params,
        actor=actor_params,
        critic=critic_params,
        actor_model_feature=actor_mf,
        critic_model_feature=critic_mf,
        cfg=cfg,
        dims=dims,
    )


def _check_obs(params: ActorCriticParams, obs: PolicyObs) -> None:
    dims, cfg = params.dims, params.cfg
    expected = (dims.history_len, dims.proprio)
    if obs.history.shape[-2:] != expected:
        raise ValueError(
            f"PolicyObs.history has shape {obs.history.shape}, expected (B, {expected[0]}, "
            f"{expected[1]}) from ObsDims."
        )
    if cfg.use_model_feature and obs.model_feature.shape[-1] != dims.model_feature:
        raise ValueError(
            f"PolicyObs.model_feature has last dim {obs.model_feature.shape[-1]}, expected "
            f"ObsDims.model_feature = {dims.model_feature}."
        )


def _encode_history(params: ActorCriticParams, obs: PolicyObs) -> Array:
    """The actor's history part: (B, history_feature_dim)."""
    _check_obs(params, obs)
    cfg = params.cfg
    if cfg.history_encoder is HistoryEncoderKind.HIM:
        est = him.estimate(params.history_encoder, cfg.him, obs.history)
        return jnp.concatenate([obs.history[..., -1, :], est], axis=-1)
    return HistoryEncoder(cfg).apply(params.history_encoder, obs.history)


def estimated_velocity(params: ActorCriticParams, obs: PolicyObs) -> Array:
    """(B, 3) base linear velocity estimated from the history [m/s] (HIM: detached, and its
    target is the next step's velocity)."""
    cfg = params.cfg
    if cfg.history_encoder is HistoryEncoderKind.HIM:
        return him.estimate(params.history_encoder, cfg.him, obs.history)[..., :VELOCITY_DIM]
    return _encode_history(params, obs)[..., -VELOCITY_DIM:]


def actor_mean_log_std(params: ActorCriticParams, obs: PolicyObs) -> tuple[Array, Array]:
    """Action mean (B, na) and the state-independent log-std (na,)."""
    cfg = params.cfg
    parts = [_encode_history(params, obs), obs.command]
    if cfg.use_model_feature:
        parts.append(WorldModelFeature(cfg).apply(params.actor_model_feature, obs.model_feature))
    return Actor(cfg, params.dims.action).apply(params.actor, jnp.concatenate(parts, axis=-1))


def actor_dist(params: ActorCriticParams, obs: PolicyObs) -> distrax.Distribution:
    """Diagonal Gaussian action distribution, batch shape (B,), event shape (na,)."""
    mean, log_std = actor_mean_log_std(params, obs)
    scale = jnp.broadcast_to(jnp.exp(log_std), mean.shape)
    return distrax.MultivariateNormalDiag(loc=mean, scale_diag=scale)


def critic_value(params: ActorCriticParams, obs: PolicyObs) -> Array:
    """(B,) value of the privileged critic."""
    cfg, dims = params.cfg, params.dims
    if obs.privileged.shape[-1] != dims.privileged or obs.scan.shape[-1] != dims.scan:
        raise ValueError(
            f"critic inputs privileged {obs.privileged.shape} / scan {obs.scan.shape} do not "
            f"match ObsDims (privileged={dims.privileged}, scan={dims.scan})."
        )
    parts = [obs.privileged, obs.scan]
    if cfg.use_model_feature:
        _check_obs(params, obs)
        parts.append(WorldModelFeature(cfg).apply(params.critic_model_feature, obs.model_feature))
    if cfg.critic_uses_proprio:
        parts.append(obs.history[..., -1, :])
    return Critic(cfg).apply(params.critic, jnp.concatenate(parts, axis=-1))
