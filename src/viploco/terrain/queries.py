"""Geometric queries on one tile: surface height, feet-on-edge, point-in-box.

All functions take a single env's :class:`~viploco.terrain.tiles.Terrain`; vmap them over a
batch of tiles. Boxes are solid, the ground is the half-space ``z <= ground_z``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

if TYPE_CHECKING:
    from viploco.terrain.tiles import Terrain

_EPS = 1e-9
_SEAM = 1e-5
"""Boxes are widened by this [m] along their x and y axes in height queries, so that float32
seams between adjacent boxes (e.g. stair steps) do not read as holes; heights are unchanged."""


def to_box_frame(center: jax.Array, rot: jax.Array, points: jax.Array) -> jax.Array:
    """Points (P, 3) world -> (P, NB, 3) in each box's frame, R^T (p - c)."""
    return jnp.einsum("kji,pkj->pki", rot, points[:, None, :] - center[None])


def surface_height_arrays(center: jax.Array, half: jax.Array, rot: jax.Array,
                          active: jax.Array, ground_z: jax.Array, xy: jax.Array) -> jax.Array:
    """:func:`surface_height` on raw box arrays (NB, ...); ``xy (..., 2)`` -> ``(...)`` [m].

    For each box, the top of the vertical line through xy clipped to the box (a slab test
    along -z), so pitched boxes (ramps) and their end faces are exact.
    """
    shape = xy.shape[:-1]
    pts = jnp.reshape(xy, (-1, 2))
    pts = jnp.concatenate([pts, jnp.zeros((pts.shape[0], 1), pts.dtype)], axis=-1)
    o = to_box_frame(center, rot, pts)  # (P, NB, 3); the line is o + t d, z_world = -t
    d = -rot[:, 2, :]  # (NB, 3) = R^T (0, 0, -1)
    inv = 1.0 / jnp.where(jnp.abs(d) < _EPS, _EPS, d)
    wide = half + jnp.array([_SEAM, _SEAM, 0.0], half.dtype)
    t1 = (-wide - o) * inv
    t2 = (wide - o) * inv
    t_in = jnp.max(jnp.minimum(t1, t2), axis=-1)
    t_out = jnp.min(jnp.maximum(t1, t2), axis=-1)
    hit = (t_in <= t_out) & active[None]
    top = jnp.max(jnp.where(hit, -t_in, -jnp.inf), axis=-1)
    return jnp.reshape(jnp.maximum(top, ground_z), shape)


def surface_height(terrain: Terrain, xy: jax.Array) -> jax.Array:
    """Top surface height [m] at horizontal points ``xy (..., 2)`` -> ``(...)``.

    The maximum over active boxes of the box's top along the vertical line through xy, and
    ``ground_z``. Every box counts, overhead ones included: under a crawl bar the "surface" is
    the bar's top, and a tilt wall reads as its top (this is how scan dots see them).
    """
    return surface_height_arrays(terrain.box_center, terrain.box_half, terrain.box_rot,
                                 terrain.box_active, terrain.ground_z, xy)


def on_edge(terrain: Terrain, points: jax.Array, margin: float = 0.05,
            z_tol: float = 0.05, low_margin: float = 0.2) -> jax.Array:
    """Which points ``(F, 3)`` [m] are on an edge -> ``(F,)`` bool.

    The public edge mask marks, along x only, the heightfield cells on both sides of every
    riser or drop: ~0.05-0.15 m on the upper side and 0.15-0.25 m on the lower side (the
    vertices its trimesh conversion moves, dilated by one 0.1 m cell). Here, for some active
    box with ``box_edge`` (assumed upright, its top face the +z face), a point is on an edge
    when its y lies within the box's y extent and either

    * it is within ``z_tol`` of the top face's height and within ``margin`` of the top face's
      x boundary (either side): the nose of a step, the lip of a gap, the top of a block; or
    * it is below the top face (by more than ``z_tol``) and at most ``low_margin`` beyond one
      of the box's x faces: the ground in front of a riser, the foot of a block, the face
      itself (a stumble).

    Between adjacent stair steps both the nose of the upper step and the inner corner of the
    lower step (the back of its top face, in front of the next riser) count.
    """
    o = to_box_frame(terrain.box_center, terrain.box_rot, points)  # (F, NB, 3)
    h = terrain.box_half[None]
    ax, ay = jnp.abs(o[..., 0]), jnp.abs(o[..., 1])
    within_y = ay <= h[..., 1]
    top_band = (ax <= h[..., 0] + margin) & (ax >= h[..., 0] - margin)
    near_top = jnp.abs(o[..., 2] - h[..., 2]) <= z_tol
    low_band = (ax > h[..., 0]) & (ax <= h[..., 0] + low_margin)
    below_top = o[..., 2] < h[..., 2] - z_tol
    flag = within_y & ((top_band & near_top) | (low_band & below_top))
    flag = flag & (terrain.box_edge & terrain.box_active)[None]
    return jnp.any(flag, axis=-1)


def box_distance(terrain: Terrain, points: jax.Array) -> jax.Array:
    """Distance [m] from each of ``points (P, 3)`` to each box volume -> ``(P, NB)``; 0 inside
    a box, inf for inactive boxes."""
    o = to_box_frame(terrain.box_center, terrain.box_rot, points)
    gap = jnp.maximum(jnp.abs(o) - terrain.box_half[None], 0.0)
    return jnp.where(terrain.box_active[None], jnp.sqrt(jnp.sum(gap * gap, axis=-1)), jnp.inf)


def inside_any_box(terrain: Terrain, points: jax.Array) -> jax.Array:
    """Whether points ``(..., 3)`` [m] lie inside (or on) an active box -> ``(...)`` bool.

    The ground half-space is not included (compare z with ``ground_z`` for that).
    """
    shape = points.shape[:-1]
    o = to_box_frame(terrain.box_center, terrain.box_rot, jnp.reshape(points, (-1, 3)))
    inside = jnp.all(jnp.abs(o) <= terrain.box_half[None], axis=-1) & terrain.box_active[None]
    return jnp.reshape(jnp.any(inside, axis=-1), shape)


def touches(terrain: Terrain, points: jax.Array, radius: jax.Array) -> jax.Array:
    """Whether spheres (centres ``points (..., 3)``, radii ``radius (...)`` [m]) touch the
    tile -> ``(...)`` bool: within the radius of the ground (``z - r <= ground_z``) or inside
    an active box grown by the radius along each of its axes (square corners: conservative).
    """
    shape = points.shape[:-1]
    p = jnp.reshape(points, (-1, 3))
    r = jnp.reshape(jnp.broadcast_to(radius, shape), (-1,))
    o = to_box_frame(terrain.box_center, terrain.box_rot, p)  # (P, NB, 3)
    inside = jnp.all(jnp.abs(o) <= terrain.box_half[None] + r[:, None, None], axis=-1)
    hit = jnp.any(inside & terrain.box_active[None], axis=-1) | (p[:, 2] - r <= terrain.ground_z)
    return jnp.reshape(hit, shape)
