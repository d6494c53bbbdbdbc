"""Geometric terrain-contact test for robot geoms the physics does not collide.

When ``PhysicsConfig.collide_penalty_bodies`` / ``collide_termination_bodies`` is off, the
solver no longer sees those geoms (fewer contacts: MJX's cost grows with the contact set),
but the collision penalty and the contact termination still need to know whether the body
touches the terrain. This module answers that from geometry: each probed geom is reduced to
a few sample points with a radius (sphere: its centre; capsule/cylinder: the two axis ends
and the middle; box: the 26 points of its 3 × 3 × 3 surface grid with radius 0), placed
with MJX's ``geom_xpos/geom_xmat``, and tested against the same terrain the depth camera
and scan dots read (:meth:`TerrainHooks.touches`). A geom "touches" when a sample point
is within its radius of the ground or inside an active box grown by the radius.

It is conservative at box corners (the grown box is square, not rounded) and can miss a thin
edge pressed against the middle of a long capsule between two sample points; both are
documented trade-offs for training speed (experiments/bench/NOTES.md).
"""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np


@dataclasses.dataclass(frozen=True)
class GeomProbe:
    """Static sample points of a set of geoms (built once from the compiled model)."""

    geoms: np.ndarray
    """(n,) geom ids."""
    owner: np.ndarray
    """(n,) output row of each geom (e.g. the penalty body it belongs to)."""
    local_points: np.ndarray
    """(n, P, 3) sample points in each geom's frame [m] (padded by repeating a point)."""
    radius: np.ndarray
    """(n,) radius around every sample point of the geom [m]."""
    num_owners: int


def _local_points(m: mujoco.MjModel, g: int) -> tuple[list[list[float]], float]:
    t, s = int(m.geom_type[g]), m.geom_size[g]
    G = mujoco.mjtGeom
    if t == int(G.mjGEOM_SPHERE):
        return [[0.0, 0.0, 0.0]], float(s[0])
    if t in (int(G.mjGEOM_CAPSULE), int(G.mjGEOM_CYLINDER)):
        return [[0.0, 0.0, -s[1]], [0.0, 0.0, 0.0], [0.0, 0.0, s[1]]], float(s[0])
    if t == int(G.mjGEOM_BOX):
        grid = [[i * s[0], j * s[1], k * s[2]]
                for i, j, k in itertools.product((-1, 0, 1), repeat=3) if (i, j, k) != (0, 0, 0)]
        return grid, 0.0
    if t == int(G.mjGEOM_ELLIPSOID):
        return [[0.0, 0.0, 0.0]], float(np.max(s[:3]))
    raise ValueError(
        f"geom {g} ({mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)!r}) has type {t}; the "
        "geometric contact test supports sphere, capsule, cylinder, box and ellipsoid geoms — "
        "use one of those for penalty/termination collision geoms, or keep their physics "
        "collisions on (PhysicsConfig.collide_*_bodies = True)")


def build_probe(m: mujoco.MjModel, geoms: np.ndarray, owner: np.ndarray,
                num_owners: int) -> GeomProbe:
    """Sample points of ``geoms`` (any of the supported primitive types)."""
    pts, rad = [], []
    for g in np.asarray(geoms, dtype=np.int64):
        p, r = _local_points(m, int(g))
        pts.append(p)
        rad.append(r)
    n_pts = max((len(p) for p in pts), default=1)
    local = np.zeros((len(pts), n_pts, 3), np.float32)
    for i, p in enumerate(pts):
        local[i] = np.asarray(p + [p[-1]] * (n_pts - len(p)), np.float32)
    return GeomProbe(geoms=np.asarray(geoms, np.int64), owner=np.asarray(owner, np.int64),
                     local_points=local, radius=np.asarray(rad, np.float32),
                     num_owners=num_owners)


def world_points(probe: GeomProbe, geom_xpos: jax.Array, geom_xmat: jax.Array) -> jax.Array:
    """(n, P, 3) world positions of the sample points, from MJX ``geom_xpos (ngeom, 3)`` and
    ``geom_xmat (ngeom, 3, 3)``."""
    pos = geom_xpos[probe.geoms]
    rot = jnp.reshape(geom_xmat[probe.geoms], (-1, 3, 3))
    return pos[:, None, :] + jnp.einsum("nij,npj->npi", rot, jnp.asarray(probe.local_points))


def per_owner(probe: GeomProbe, touching: jax.Array) -> jax.Array:
    """(num_owners,) bool: some geom of the owner touches (``touching (n,)`` per geom)."""
    onehot = probe.owner[:, None] == np.arange(probe.num_owners)[None, :]
    return jnp.any(touching[:, None] & jnp.asarray(onehot), axis=0)
