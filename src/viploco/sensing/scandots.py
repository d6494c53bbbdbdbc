"""Scan dots (the critic's height scan, fact sheet C): a 17 x 11 grid of terrain heights."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from viploco.terrain.queries import surface_height
from viploco.terrain.tiles import Terrain


@dataclasses.dataclass(frozen=True)
class ScanConfig:
    """Grid of scan points around the base, yaw-rotated with it.

    Point index = ix * ny + iy (x outer, y inner), as in the public code.
    """

    x_range: tuple[float, float] = (-0.8, 0.8)
    """First and last x offset [m] (base yaw frame, forward positive)."""
    nx: int = 17
    y_range: tuple[float, float] = (-0.5, 0.5)
    """First and last y offset [m] (left positive)."""
    ny: int = 11
    clip: float = 1.0
    """Relative heights are clipped to +-clip [m] ..."""
    scale: float = 5.0
    """... then multiplied by this (observation scale "height" 5)."""

    @property
    def num_points(self) -> int:
        return self.nx * self.ny

    def offsets(self) -> np.ndarray:
        """(nx * ny, 2) xy offsets [m] in the base yaw frame."""
        xs = np.linspace(*self.x_range, self.nx)
        ys = np.linspace(*self.y_range, self.ny)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        return np.stack([gx.ravel(), gy.ravel()], axis=-1).astype(np.float32)


def scan_points(base_pos: jax.Array, yaw: jax.Array, cfg: ScanConfig) -> jax.Array:
    """(nx * ny, 3) world scan points [m]: the grid rotated by ``yaw`` about the base
    position; z is the base height (only xy is sampled)."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    off = jnp.asarray(cfg.offsets())
    xy = base_pos[:2] + jnp.stack([c * off[:, 0] - s * off[:, 1],
                                   s * off[:, 0] + c * off[:, 1]], axis=-1)
    return jnp.concatenate([xy, jnp.full((xy.shape[0], 1), base_pos[2])], axis=-1)


def scan_dots(terrain: Terrain, base_pos: jax.Array, yaw: jax.Array, height_norm: float,
              cfg: ScanConfig) -> jax.Array:
    """(nx * ny,) scan-dot observation clip(z_base - height_norm - h, +-clip) * scale.

    ``h`` is :func:`viploco.terrain.queries.surface_height`, the exact top surface of all
    boxes and the ground (the public code takes the min of three heightfield cells). Every
    box counts, so a crawl bar reads as its top (an obstacle as tall as the bar's top, which
    saturates at -clip * scale) and tilt walls read as walls; the public scan does not see
    these boxes at all.

    Args:
      base_pos: (3,) base position [m].
      yaw: () base yaw [rad].
      height_norm: nominal base height [m] (Go1 .3, Cassie .5, TRON1 .3).
    """
    h = surface_height(terrain, scan_points(base_pos, yaw, cfg)[:, :2])
    return jnp.clip(base_pos[2] - height_norm - h, -cfg.clip, cfg.clip) * cfg.scale
