"""Reward terms (Table I of the paper) as named pure functions.

Each term maps a :class:`RewardContext` (everything a term may read, computed once
per step) to a scalar. The total is ``sum(scale[name] * term(ctx)) * dt`` with the
scales from the robot spec; every term is logged as ``reward/<name>``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp
from flax import struct

from viploco.env.config import RewardConfig


@struct.dataclass
class RewardContext:
    """Per-step quantities the reward terms read (one env)."""

    command: jax.Array
    """(3,) [vx, vy, yaw rate] command."""
    lin_vel: jax.Array
    """(3,) base linear velocity in the base frame [m/s]."""
    ang_vel: jax.Array
    """(3,) base angular velocity in the base frame [rad/s]."""
    heading: jax.Array
    """() base yaw in the tile frame [rad]."""
    torques: jax.Array
    """(nj,) applied joint torques of the last substep [N m]."""
    qvel: jax.Array
    """(nj,) joint velocities [rad/s]."""
    last_qvel: jax.Array
    """(nj,) joint velocities one policy step ago [rad/s]."""
    q_offset: jax.Array
    """(nj,) q - q0 [rad] (0 for wheels)."""
    action: jax.Array
    """(na,) current action."""
    last_action: jax.Array
    """(na,) previous action."""
    leg_mask: jax.Array
    """(nj,) 1 for position-controlled (leg) joints, 0 for wheels."""
    wheel_mask: jax.Array
    """(nj,) 1 for wheels."""
    feet_air_time: jax.Array
    """(nf,) air time before this step's touchdown [s]."""
    first_contact: jax.Array
    """(nf,) bool, foot touched down at this step."""
    foot_force: jax.Array
    """(nf, 3) world-frame contact force on each foot [N]."""
    penalty_contact: jax.Array
    """(npen,) bool, penalty body touching the terrain (contact force above
    ``RewardConfig.collision_threshold``, or the geometric test when the physics does not
    collide penalty bodies)."""
    feet_on_edge: jax.Array
    """(nf,) bool, foot in contact on a terrain edge."""
    constraint_active: jax.Array
    """() bool, feet_edge/feet_stumble active (level and terrain type rule)."""
    cheat_active: jax.Array
    """() bool, heading cheat check active (every terrain but flat)."""
    terminated: jax.Array
    """() bool, failure termination at this step."""
    dt: float = struct.field(pytree_node=False, default=0.02)
    """Policy step [s]."""


Term = Callable[[RewardContext, RewardConfig], jax.Array]


def clipped_velocity(v: jax.Array, cmd: jax.Array, margin: float) -> jax.Array:
    """Paper's clip: v is capped at cmd + margin for cmd >= 0 and floored at cmd - margin for
    cmd <= 0 (both at cmd = 0: clipped to [-margin, margin], symmetric in the sign of v)."""
    lo = jnp.where(cmd > 0, -jnp.inf, cmd - margin)
    hi = jnp.where(cmd < 0, jnp.inf, cmd + margin)
    return jnp.clip(v, lo, hi)


def tracking_lin(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    v = clipped_velocity(c.lin_vel[:2], c.command[:2], cfg.tracking_clip_margin)
    return jnp.exp(-jnp.sum(jnp.square(c.command[:2] - v)) / cfg.tracking_sigma)


def tracking_ang(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    return jnp.exp(-jnp.square(c.command[2] - c.ang_vel[2]) / cfg.tracking_sigma)


def torques(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    return jnp.sum(jnp.square(c.torques))           # every joint, wheels included (fact sheet)


def dof_acc(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    return jnp.sum(jnp.square((c.qvel - c.last_qvel) / c.dt))  # every joint, as torques


def action_rate(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    return jnp.sum(jnp.square(c.action - c.last_action) * c.leg_mask)


def dof_error(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    return jnp.sum(jnp.square(c.q_offset) * c.leg_mask)


def lin_vel_z(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    return jnp.square(c.lin_vel[2])


def feet_air_time(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    moving = jnp.linalg.norm(c.command[:2]) > cfg.air_time_min_command
    r = jnp.sum((c.feet_air_time - cfg.air_time_target) * c.first_contact)
    return r * moving


def wheel_vel(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    """TronA1-W wheel penalty: L1 of the wheel speeds [rad/s]."""
    return jnp.sum(jnp.abs(c.qvel) * c.wheel_mask)


def collision(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    return jnp.sum(c.penalty_contact.astype(jnp.float32))


def feet_stumble(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    fxy = jnp.linalg.norm(c.foot_force[:, :2], axis=-1)
    hit = jnp.any(fxy > cfg.stumble_ratio * jnp.abs(c.foot_force[:, 2]))
    return hit.astype(jnp.float32) * c.constraint_active


def feet_edge(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    return jnp.sum(c.feet_on_edge.astype(jnp.float32)) * c.constraint_active


def cheat(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    return (jnp.abs(c.heading) > cfg.cheat_heading).astype(jnp.float32) * c.cheat_active


def stuck(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    s = (jnp.abs(c.lin_vel[0]) < cfg.stuck_speed) & (jnp.abs(c.command[0]) > cfg.stuck_command)
    return s.astype(jnp.float32)


def termination(c: RewardContext, cfg: RewardConfig) -> jax.Array:
    return c.terminated.astype(jnp.float32)


REWARD_TERMS: Mapping[str, Term] = {
    "tracking_lin": tracking_lin,
    "tracking_ang": tracking_ang,
    "torques": torques,
    "dof_acc": dof_acc,
    "action_rate": action_rate,
    "dof_error": dof_error,
    "lin_vel_z": lin_vel_z,
    "feet_air_time": feet_air_time,
    "wheel_vel": wheel_vel,
    "collision": collision,
    "feet_stumble": feet_stumble,
    "feet_edge": feet_edge,
    "cheat": cheat,
    "stuck": stuck,
    "termination": termination,
}
"""Every reward term by name; a robot spec's [rewards] table must use these names."""

# Terms excluded from the only_positive_rewards clip (legged_gym adds them after clipping).
_UNCLIPPED = ("termination",)


def check_scales(scales: Mapping[str, float], robot: str) -> None:
    unknown = sorted(set(scales) - set(REWARD_TERMS))
    if unknown:
        raise ValueError(
            f"robot {robot!r}: unknown reward term(s) {unknown} in spec.toml [rewards]; "
            f"known terms: {', '.join(REWARD_TERMS)}")


def compute_reward(ctx: RewardContext, scales: Mapping[str, float], cfg: RewardConfig,
                   only_positive: bool) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Total reward (times dt) and the per-term scaled values (times dt)."""
    terms = {name: scales[name] * REWARD_TERMS[name](ctx, cfg) * ctx.dt
             for name in REWARD_TERMS if scales.get(name, 0.0) != 0.0}
    clipped = sum((v for k, v in terms.items() if k not in _UNCLIPPED), jnp.zeros(()))
    if only_positive:
        clipped = jnp.maximum(clipped, 0.0)
    total = clipped + sum((v for k, v in terms.items() if k in _UNCLIPPED), jnp.zeros(()))
    return total, {f"reward/{k}": v for k, v in terms.items()}
