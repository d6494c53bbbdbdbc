"""Typed state pytrees of the locomotion env (one env; vmap adds a leading axis)."""

from __future__ import annotations

from typing import Any

import jax
from flax import struct
from mujoco import mjx


@struct.dataclass
class Observation:
    """What the networks and the internal model see (nj joints, na actions, nf feet).

    Layouts are documented in docs/ARCHITECTURE.md ("Env observation slots").
    """

    proprio: jax.Array
    """(P,) current proprioception: ang-vel*0.25 (3), gravity (3), cmd*(1,1,.25) (3), q-q0 (nj),
    qd*0.05 (nj), previous action (na)."""
    history: jax.Array
    """(L, P) last L proprio vectors, oldest first (L = EnvConfig.history_length)."""
    privileged: jax.Array
    """(D,) privileged vector for the critic (layout: observations.privileged)."""
    scan: jax.Array
    """(187,) scan dots, clip(z_base - height_norm - h, ±1) * 5."""
    depth: jax.Array
    """(H, W) depth image in [-0.5, 0.5], refreshed every model_decimation policy steps."""
    com_state: jax.Array
    """(12 + 2 nj,) kinodynamic target x: base pos [m] (world), rpy [rad], lin vel [m/s] (world),
    ang vel [rad/s] (body), q [rad], qd [rad/s]."""


@struct.dataclass
class DomainParams:
    """Per-env randomised physical parameters (drawn at reset)."""

    friction: jax.Array
    """() foot friction coefficient."""
    added_mass: jax.Array
    """() mass added to the base [kg]."""
    com_shift: jax.Array
    """(3,) base CoM shift [m]."""
    link_mass_scale: jax.Array
    """(nbody,) scale of every body's mass (base entry 1)."""
    kp_scale: jax.Array
    """(nj,) P-gain factors."""
    kd_scale: jax.Array
    """(nj,) D-gain factors."""


@struct.dataclass
class EnvInfo:
    """Per-env bookkeeping carried between steps."""

    key: jax.Array
    """PRNG key of this env."""
    step: jax.Array
    """() int32 policy steps since reset."""
    command: jax.Array
    """(3,) [vx [m/s], vy [m/s], yaw rate [rad/s]]."""
    heading_mode: jax.Array
    """() bool: yaw rate follows heading 0 (True) or is sampled directly (False)."""
    last_action: jax.Array
    """(na,) previous policy action (clipped, unscaled)."""
    last_qvel: jax.Array
    """(nj,) joint velocities at the previous policy step [rad/s]."""
    feet_air_time: jax.Array
    """(nf,) time since each foot left the ground [s]."""
    last_contact: jax.Array
    """(nf,) bool, foot in contact at the previous step."""
    history: jax.Array
    """(L, P) proprio history."""
    domain: DomainParams
    origin: jax.Array
    """(3,) spawn position [m] (for ``episode/distance``; the curriculum measures from the
    tile centre, the tile frame's origin)."""
    terrain: Any
    """Terrain of this env (viploco.terrain.tiles.Terrain)."""
    depth: jax.Array
    """(H, W) held depth image."""
    camera_pitch: jax.Array
    """() camera pitch of this episode [rad] (nominal + noise)."""
    episode_return: jax.Array
    """() undiscounted return so far."""


@struct.dataclass
class EnvState:
    """Full state of one env."""

    data: mjx.Data
    """MJX physics state. At an episode's first state (``time == 0``: from ``reset`` or
    an auto-reset) only its integration state (qpos, qvel, ...; ``physics.INTEGRATION_STATE``)
    is the episode's: no forward pass has run, so the derived fields (poses, contacts) are
    placeholders or the last episode's until the first step recomputes them."""
    obs: Observation
    reward: jax.Array
    """() reward of the last step (scaled, times dt)."""
    done: jax.Array
    """() bool, episode ended at the last step (terminated or timed out); the state is already reset."""
    terminated: jax.Array
    """() bool, ended by a failure (not a timeout)."""
    truncated: jax.Array
    """() bool, ended by the timeout."""
    info: EnvInfo
    metrics: dict[str, jax.Array]
    """Scalar per-step metrics: every reward term ('reward/<name>', scaled), plus episode stats."""
