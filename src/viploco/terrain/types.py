"""Terrain type and difficulty-level enumeration (fact sheet section C)."""

from __future__ import annotations

import enum

import jax
import jax.numpy as jnp


class TerrainType(enum.IntEnum):
    """Terrain types, in the order used by every per-type tuple (e.g. curriculum proportions).

    ``FLAT`` is the public code's "rough-flat" column (rough noise on the quadruped tile, plain
    flat for bipeds). ``DISCRETE`` is used by the biped curriculum only.
    """

    FLAT = 0
    SLOPE = 1
    STAIRS_UP = 2
    STAIRS_DOWN = 3
    GAP = 4
    CLIMB = 5
    TILT = 6
    CRAWL = 7
    DISCRETE = 8


NUM_TYPES: int = len(TerrainType)
NUM_LEVELS: int = 10
"""Difficulty levels 0..9; difficulty d = level / NUM_LEVELS (0.0 ... 0.9)."""


def difficulty(level: jax.Array | int) -> jax.Array:
    """Difficulty d = level / 10 as float32 (public code: d = row / num_rows)."""
    return jnp.asarray(level, jnp.float32) / NUM_LEVELS
