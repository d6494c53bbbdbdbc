"""Small pure helpers on MJX data: Euler angles, angle wrapping, contact forces, the
integration state.

Rotation matrices come from :func:`viploco.sensing.camera.quat_to_rot` (one implementation).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from mujoco import mjx


def quat_to_rpy(q: jax.Array) -> jax.Array:
    """(4,) quaternion (w, x, y, z) -> (3,) roll, pitch, yaw [rad] (ZYX convention)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return jnp.stack([roll, pitch, yaw])


def wrap_angle(a: jax.Array) -> jax.Array:
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


# MuJoCo's integration state (mjSTATE_INTEGRATION: time, qpos, qvel, act, history, warm start,
# plugin state and the user inputs): what a step reads. Every other mjx.Data field (poses,
# inertias, contacts, constraint rows ...) is recomputed by the step's forward pass first.
INTEGRATION_STATE = ("time", "qpos", "qvel", "act", "history", "qacc_warmstart",
                     "plugin_state", "ctrl", "qfrc_applied", "xfrc_applied", "eq_active",
                     "mocap_pos", "mocap_quat", "userdata")


def select_state(pred: jax.Array, new: mjx.Data, old: mjx.Data) -> mjx.Data:
    """``old`` with its integration state replaced by ``new``'s where ``pred`` (one env's
    () bool). The next step continues exactly as from ``new`` (same trajectory, bitwise);
    the derived fields keep ``old``'s values until that step recomputes them, so read none of
    them before it (e.g. ``geom_xpos`` at an episode's first step)."""
    return old.replace(**{f: jnp.where(pred, getattr(new, f), getattr(old, f))
                          for f in INTEGRATION_STATE})


def contact_forces_world(d: mjx.Data) -> jax.Array:
    """(ncon, 3) world-frame contact force of every contact (pyramidal cone, condim 3).

    Inactive contacts (beyond their margin) carry zero force.
    """
    c = d._impl.contact
    addr = jnp.asarray(c.efc_address)
    efc = d._impl.efc_force
    rows = efc[addr[:, None] + jnp.arange(4)[None, :]]  # (ncon, 4) pyramid edges
    mu = c.friction[:, :2]
    local = jnp.stack([rows.sum(-1), (rows[:, 0] - rows[:, 1]) * mu[:, 0],
                       (rows[:, 2] - rows[:, 3]) * mu[:, 1]], axis=-1)
    world = jnp.einsum("ci,cij->cj", local, c.frame)
    return world * (addr >= 0)[:, None]


def forces_on(d: mjx.Data, forces: jax.Array, geoms: jax.Array, owner: jax.Array,
              num_owners: int, others: jax.Array) -> jax.Array:
    """(num_owners, 3) summed world-frame contact force that ``others`` exert on ``geoms``
    (a foot standing on the floor or on a box: +z).

    ``forces`` (ncon, 3) from :func:`contact_forces_world` (computed once per step and shared
    by every query), ``geoms`` (n,) geom ids, ``owner`` (n,) which output row each geom
    belongs to, ``others`` (m,) geom ids of the counterpart (the terrain).
    """
    c = d._impl.contact
    f = forces
    g1, g2 = c.geom1, c.geom2
    is_other1 = jnp.any(g1[:, None] == others[None, :], axis=1)
    is_other2 = jnp.any(g2[:, None] == others[None, :], axis=1)
    # a contact's force acts on its geom2 (and its reaction on geom1): MJX orders a pair by
    # geom type, so a foot is geom2 against the floor (plane) but geom1 against a box
    m1 = (g2[None, :] == geoms[:, None]) & is_other1[None, :]
    m2 = (g1[None, :] == geoms[:, None]) & is_other2[None, :]
    per_geom = (m1.astype(f.dtype) - m2.astype(f.dtype)) @ f  # (n, 3) force ON each geom
    onehot = (owner[:, None] == jnp.arange(num_owners)[None, :]).astype(f.dtype)  # (n, owners)
    return onehot.T @ per_geom
