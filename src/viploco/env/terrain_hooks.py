"""What the env asks of the terrain: the interface, and the flat-ground implementation.

The env never looks inside a terrain pytree; it calls these hooks. The box-tile
terrains of :mod:`viploco.terrain` implement the same interface
(:class:`viploco.env.tile_terrain.TileTerrainHooks`).
"""

from __future__ import annotations

from typing import Any, Protocol

import jax
import jax.numpy as jnp
from mujoco import mjx

from viploco.robots.model import RobotIndex


class TerrainHooks(Protocol):
    physics_slots: int
    """Terrain box slots of the shared window (every colliding body against each)."""
    slots_per_foot: int
    """Slots per foot when only the feet collide in the solver (0 = the shared window)."""
    depth_shape: tuple[int, int]
    """(H, W) of the depth image."""

    def initial(self, key: jax.Array) -> Any: ...
    def spawn(self, terrain: Any, key: jax.Array) -> jax.Array: ...
    def heading_mode(self, terrain: Any) -> jax.Array: ...
    def level(self, terrain: Any) -> jax.Array: ...
    def apply_physics(self, sys: mjx.Model, terrain: Any, base_pos: jax.Array,
                      feet_pos: jax.Array, index: RobotIndex) -> mjx.Model:
        """The model with the terrain slots (``index.terrain_geoms``, owners
        ``index.terrain_slot_foot``) filled for this policy step; ``base_pos (3,)``,
        ``feet_pos (nf, 3)`` world positions [m] at the start of the step."""
        ...
    def feet_on_edge(self, terrain: Any, feet_pos: jax.Array) -> jax.Array: ...
    def touches(self, terrain: Any, points: jax.Array, radius: jax.Array) -> jax.Array: ...
    def constraint_active(self, terrain: Any, min_level: int) -> jax.Array: ...
    def cheat_active(self, terrain: Any) -> jax.Array: ...
    def scan(self, terrain: Any, base_pos: jax.Array, yaw: jax.Array,
             height_norm: float) -> jax.Array: ...
    def depth(self, terrain: Any, base_pos: jax.Array, base_quat: jax.Array, pitch: jax.Array,
              mount_pos: jax.Array, far: float, key: jax.Array,
              previous: jax.Array) -> jax.Array:
        """Normalised depth image; ``key`` feeds the camera's noise model, ``previous`` (the
        held image) is what a dropped frame returns."""
        ...
    def next_episode(self, terrain: Any, walked: jax.Array, commanded: jax.Array,
                     key: jax.Array) -> Any: ...


class FlatTerrainHooks:
    """Flat ground (the floor plane at z = 0), free yaw commands, no depth camera."""

    physics_slots = 0
    slots_per_foot = 0
    depth_shape = (0, 0)

    def initial(self, key: jax.Array) -> Any:
        return jnp.zeros((), jnp.int32)  # the level (always 0)

    def spawn(self, terrain: Any, key: jax.Array) -> jax.Array:
        xy = jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0)
        return jnp.concatenate([xy, jnp.zeros(1)])

    def heading_mode(self, terrain: Any) -> jax.Array:
        return jnp.zeros((), bool)

    def level(self, terrain: Any) -> jax.Array:
        return terrain

    def apply_physics(self, sys: mjx.Model, terrain: Any, base_pos: jax.Array,
                      feet_pos: jax.Array, index: RobotIndex) -> mjx.Model:
        return sys

    def feet_on_edge(self, terrain: Any, feet_pos: jax.Array) -> jax.Array:
        return jnp.zeros(feet_pos.shape[0], bool)

    def touches(self, terrain: Any, points: jax.Array, radius: jax.Array) -> jax.Array:
        """Spheres (``points (..., 3)``, ``radius (...)``) touching the floor -> (...) bool."""
        return points[..., 2] - radius <= 0.0

    def constraint_active(self, terrain: Any, min_level: int) -> jax.Array:
        return jnp.zeros((), bool)

    def cheat_active(self, terrain: Any) -> jax.Array:
        return jnp.zeros((), bool)

    def scan(self, terrain: Any, base_pos: jax.Array, yaw: jax.Array,
             height_norm: float) -> jax.Array:
        return jnp.full((187,), jnp.clip(base_pos[2] - height_norm, -1.0, 1.0) * 5.0)

    def depth(self, terrain: Any, base_pos: jax.Array, base_quat: jax.Array, pitch: jax.Array,
              mount_pos: jax.Array, far: float, key: jax.Array,
              previous: jax.Array) -> jax.Array:
        return jnp.zeros((0, 0))

    def next_episode(self, terrain: Any, walked: jax.Array, commanded: jax.Array,
                     key: jax.Array) -> Any:
        return terrain
