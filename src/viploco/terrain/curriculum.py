"""Terrain curriculum: type assignment per env and level promotion/demotion (fact sheet C).

All envs start at level 0. At each reset, an env is promoted when it walked farther than
``promote_distance``; otherwise it is demoted when it walked less than ``demote_factor`` times
the commanded distance. Levels that pass the top are sent to a random level.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from viploco.terrain.types import NUM_LEVELS, NUM_TYPES, TerrainType


def _proportions(**by_name: float) -> tuple[float, ...]:
    return tuple(float(by_name.get(t.name, 0.0)) for t in TerrainType)


def quadruped_proportions() -> tuple[float, ...]:
    """Go1 and TRON1 (fact sheet C): slope .05, stairs up .15, down .15, gap .25, climb .25,
    tilt .05, crawl .05, rough-flat .05."""
    return _proportions(FLAT=0.05, SLOPE=0.05, STAIRS_UP=0.15, STAIRS_DOWN=0.15, GAP=0.25,
                        CLIMB=0.25, TILT=0.05, CRAWL=0.05)


def cassie_proportions() -> tuple[float, ...]:
    """Cassie (fact sheet C): slope .05, stairs up .15, down .15, discrete .10, gap .20, climb .20,
    tilt .05, crawl .05, flat .05."""
    return _proportions(FLAT=0.05, SLOPE=0.05, STAIRS_UP=0.15, STAIRS_DOWN=0.15,
                        DISCRETE=0.10, GAP=0.20, CLIMB=0.20, TILT=0.05, CRAWL=0.05)


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    """Curriculum settings. ``proportions`` is aligned with :class:`TerrainType`."""

    proportions: tuple[float, ...] = dataclasses.field(default_factory=quadruped_proportions)
    """Fraction of envs per terrain type, in TerrainType order; sums to 1."""
    promote_distance: float = 4.0
    """Promote when the distance walked from the spawn exceeds this [m]."""
    demote_factor: float = 0.5
    """Demote when the distance walked is below this times the commanded distance."""
    episode_s: float = 20.0
    """Episode length [s] used for the commanded distance (|cmd| * episode_s)."""
    num_columns: int = 20
    """Columns of the public terrain grid; env type = column of floor(idx * cols / envs)."""
    num_levels: int = NUM_LEVELS

    def __post_init__(self) -> None:
        if len(self.proportions) != NUM_TYPES:
            raise ValueError(f"CurriculumConfig.proportions needs {NUM_TYPES} entries (one per "
                             f"TerrainType: {[t.name for t in TerrainType]}), got "
                             f"{len(self.proportions)}")
        if min(self.proportions) < 0 or abs(sum(self.proportions) - 1.0) > 1e-6:
            raise ValueError(f"CurriculumConfig.proportions must be >= 0 and sum to 1, got "
                             f"{self.proportions}")


def assign_types(num_envs: int, proportions: tuple[float, ...],
                 num_columns: int = 20) -> jax.Array:
    """(num_envs,) int32 terrain type per env, deterministic.

    Env ``idx`` gets column ``floor(idx * num_columns / num_envs)``; a column's type is the
    first type whose cumulative proportion exceeds ``column / num_columns + 0.001`` (as the
    public code picks a column's terrain).
    """
    if num_envs < 1:
        raise ValueError("assign_types: num_envs must be >= 1")
    idx = np.arange(num_envs)
    column = (idx * num_columns) // num_envs
    choice = column / num_columns + 0.001
    cumulative = np.cumsum(np.asarray(proportions, np.float64))
    types = np.searchsorted(cumulative, choice, side="right")
    return jnp.asarray(np.minimum(types, len(proportions) - 1), jnp.int32)


def commanded_distance(command_speed: jax.Array, cfg: CurriculumConfig) -> jax.Array:
    """Distance [m] the command asks for over a full episode: |cmd_xy| * episode_s."""
    return command_speed * cfg.episode_s


def update_levels(levels: jax.Array, walked_distance: jax.Array,
                  commanded_distance: jax.Array, key: jax.Array,
                  cfg: CurriculumConfig, mask: jax.Array | None = None) -> jax.Array:
    """New levels ``(B,)`` int32 after an episode.

    Args:
      levels: (B,) current levels.
      walked_distance: (B,) horizontal distance from the spawn point at episode end [m].
      commanded_distance: (B,) |cmd| * episode_s [m] (see :func:`commanded_distance`).
      key: PRNG key for the random level of envs that passed the top.
      mask: optional (B,) bool; envs where it is False keep their level.
    """
    up = walked_distance > cfg.promote_distance
    down = (walked_distance < cfg.demote_factor * commanded_distance) & ~up
    new = levels + up.astype(levels.dtype) - down.astype(levels.dtype)
    rand = jax.random.randint(key, levels.shape, 0, cfg.num_levels, levels.dtype)
    new = jnp.where(new >= cfg.num_levels, rand, jnp.maximum(new, 0))
    if mask is not None:
        new = jnp.where(mask, new, levels)
    return new.astype(jnp.int32)


def mean_level_per_type(types: jax.Array, levels: jax.Array,
                        num_types: int = NUM_TYPES) -> jax.Array:
    """(num_types,) mean level of the envs of each type; NaN for types with no env."""
    onehot = jax.nn.one_hot(types, num_types, dtype=jnp.float32)  # (B, T)
    count = onehot.sum(0)
    total = (onehot * levels.astype(jnp.float32)[:, None]).sum(0)
    return jnp.where(count > 0, total / jnp.maximum(count, 1.0), jnp.nan)
