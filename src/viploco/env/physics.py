"""Small pure helpers that read MJX data: Euler angles, angle wrapping, contact forces.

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
    """(num_owners, 3) summed world-frame contact force between ``geoms`` and ``others``.

    ``forces`` (ncon, 3) from :func:`contact_forces_world` (computed once per step and shared
    by every query), ``geoms`` (n,) geom ids, ``owner`` (n,) which output row each geom
    belongs to, ``others`` (m,) geom ids of the counterpart (the terrain).
    """
    c = d._impl.contact
    f = forces
    g1, g2 = c.geom1, c.geom2
    is_other1 = jnp.any(g1[:, None] == others[None, :], axis=1)
    is_other2 = jnp.any(g2[:, None] == others[None, :], axis=1)
    m1 = (g2[None, :] == geoms[:, None]) & is_other1[None, :]
    m2 = (g1[None, :] == geoms[:, None]) & is_other2[None, :]
    per_geom = (m1 | m2).astype(f.dtype) @ f  # (n, 3)
    onehot = (owner[:, None] == jnp.arange(num_owners)[None, :]).astype(f.dtype)  # (n, owners)
    return onehot.T @ per_geom
