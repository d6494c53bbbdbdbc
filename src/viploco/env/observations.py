"""Observation vectors as pure functions (layouts in docs/ARCHITECTURE.md)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from viploco.env.config import EnvConfig
from viploco.env.state import DomainParams


def proprio_size(num_joints: int, num_actions: int) -> int:
    """Length P of the proprio vector."""
    return 9 + 2 * num_joints + num_actions


def proprio(ang_vel: jax.Array, gravity: jax.Array, command: jax.Array, q_offset: jax.Array,
            qd: jax.Array, last_action: jax.Array, cfg: EnvConfig) -> jax.Array:
    """(P,) = [ang_vel*0.25, gravity, cmd*(1,1,.25), q-q0, qd*0.05, last action]."""
    return jnp.concatenate([
        ang_vel * cfg.ang_vel_scale, gravity,
        command * jnp.array([1.0, 1.0, cfg.ang_vel_scale]),
        q_offset, qd * cfg.dof_vel_scale, last_action])


def privileged_size(num_feet: int, num_penalty: int, num_joints: int) -> int:
    return 3 + 3 * num_feet + num_feet + num_penalty + 1 + 1 + 3 + 2 * num_joints


def privileged(lin_vel: jax.Array, foot_force: jax.Array, contact: jax.Array,
               penalty_contact: jax.Array, domain: DomainParams, base_body: int,
               cfg: EnvConfig) -> jax.Array:
    """(D,) = [base lin vel (3, body frame), foot forces*0.005 (3 nf), foot contact flags (nf),
    penalty-body contact flags (np), friction, added mass, CoM shift*20 (3),
    (Kp factor - 1)*5 (nj), (Kd factor - 1)*5 (nj)]."""
    return jnp.concatenate([
        lin_vel, (foot_force * cfg.contact_force_scale).reshape(-1),
        contact.astype(jnp.float32), penalty_contact.astype(jnp.float32),
        domain.friction[None], domain.added_mass[None], domain.com_shift * cfg.com_shift_scale,
        (domain.kp_scale - 1.0) * cfg.gain_scale, (domain.kd_scale - 1.0) * cfg.gain_scale])
