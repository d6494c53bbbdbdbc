"""Rigid-body prior d^x: one explicit (or semi-implicit) Euler step of the kinodynamic CoM state.

State layout (dx = 12 + 2 nj): pos (3) [m], rpy (3) [rad], lin vel (3) [m/s], ang vel
(3, body) [rad/s], q (nj) [rad], q̇ (nj) [rad/s]; position, yaw and linear velocity in the
anchor's heading frame (``viploco.model.frames``; gravity is along -z in it as in the world).
Euler angles are roll-pitch-yaw with R = Rz(yaw) Ry(pitch) Rx(roll).

With force F (world frame) [N], torque tau (body frame) [N m], joint-velocity
change dq̇ [rad/s], mass m [kg] and diagonal inertia I [kg m^2] (body frame):

    pos'   = pos + dt * v
    rpy'   = rpy + dt * E(rpy)^-1 omega
    v'     = v + dt * (F / m + g)
    omega' = omega + dt * I^-1 (tau - omega x (I omega))
    q'     = q + dt * q̇
    q̇'     = q̇ + dq̇

Semi-implicit (symplectic) Euler, ``semi_implicit=True``: the velocities are updated first
and the positions integrate the *new* ones (pos' = pos + dt v', rpy' = rpy + dt E(rpy)^-1
omega', q' = q + dt q̇'), so the network's force, torque and joint-velocity change reach every
entry of the next state. In the explicit step they cannot move pos', rpy' or q' at all.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from viploco.model.config import COM_BASE_DIM

GRAVITY: tuple[float, float, float] = (0.0, 0.0, -9.81)
"""Gravity acceleration in the world frame [m/s^2]."""

_MIN_COS_PITCH = 1e-2  # keeps the Euler-rate map finite near pitch = +-pi/2


def split_com_state(x: jax.Array) -> tuple[jax.Array, ...]:
    """Split (..., 12 + 2 nj) into (pos, rpy, vel, omega, q, qd)."""
    nj = (x.shape[-1] - COM_BASE_DIM) // 2
    if x.shape[-1] != COM_BASE_DIM + 2 * nj:
        raise ValueError(f"Kinodynamic state has {x.shape[-1]} entries; expected 12 + 2*nj.")
    pos, rpy, vel, omega = (x[..., 3 * i: 3 * i + 3] for i in range(4))
    q = x[..., COM_BASE_DIM: COM_BASE_DIM + nj]
    qd = x[..., COM_BASE_DIM + nj:]
    return pos, rpy, vel, omega, q, qd


def euler_rates(rpy: jax.Array, omega_body: jax.Array) -> jax.Array:
    """d(rpy)/dt [rad/s] from the body-frame angular velocity (ZYX Euler angles)."""
    roll, pitch = rpy[..., 0], rpy[..., 1]
    wx, wy, wz = omega_body[..., 0], omega_body[..., 1], omega_body[..., 2]
    sr, cr = jnp.sin(roll), jnp.cos(roll)
    cp = jnp.cos(pitch)
    cp = jnp.where(cp >= 0.0, jnp.maximum(cp, _MIN_COS_PITCH), jnp.minimum(cp, -_MIN_COS_PITCH))
    tp = jnp.sin(pitch) / cp
    roll_dot = wx + sr * tp * wy + cr * tp * wz
    pitch_dot = cr * wy - sr * wz
    yaw_dot = (sr * wy + cr * wz) / cp
    return jnp.stack([roll_dot, pitch_dot, yaw_dot], axis=-1)


def rigid_body_step(
    x: jax.Array,
    force: jax.Array,
    torque: jax.Array,
    qd_change: jax.Array,
    mass: jax.Array,
    inertia: jax.Array,
    dt: float,
    gravity: tuple[float, float, float] = GRAVITY,
    semi_implicit: bool = False,
) -> jax.Array:
    """One explicit (default) or semi-implicit Euler step (module docstring).

    Args:
      x: (..., dx) kinodynamic state.
      force: (..., 3) force [N] in the frame of the position and velocity.
      torque: (..., 3) body-frame torque [N m].
      qd_change: (..., nj) joint-velocity change over the step [rad/s].
      mass: () mass [kg], > 0.
      inertia: (3,) diagonal body inertia [kg m^2], > 0.
      dt: step [s].
      gravity: world-frame gravity [m/s^2].
      semi_implicit: positions integrate the updated velocities instead of the old ones.
    Returns:
      (..., dx) next state.
    """
    pos, rpy, vel, omega, q, qd = split_com_state(x)
    g = jnp.asarray(gravity, dtype=x.dtype)
    gyro = jnp.cross(omega, inertia * omega)
    vel_new = vel + dt * (force / mass + g)
    omega_new = omega + dt * (torque - gyro) / inertia
    qd_new = qd + qd_change
    v, w, jv = (vel_new, omega_new, qd_new) if semi_implicit else (vel, omega, qd)
    new = (pos + dt * v, rpy + dt * euler_rates(rpy, w), vel_new, omega_new, q + dt * jv, qd_new)
    return jnp.concatenate(new, axis=-1)
