"""Build an env from a robot name and a terrain choice (what the CLIs call)."""

from __future__ import annotations

import dataclasses
from typing import Any

from viploco.env.config import EnvConfig
from viploco.env.core import LocomotionEnv
from viploco.env.tile_terrain import TileTerrainConfig, TileTerrainHooks
from viploco.robots.model import PhysicsConfig
from viploco.robots.spec import RobotSpec, RobotSpecError, load_spec
from viploco.terrain.tiles import TerrainConfig
from viploco.terrain.types import TerrainType


def terrain_name(t: TerrainType) -> str:
    """The command-line name of tile type ``t``: its lower-case name, except ``FLAT``, which
    is 'rough_flat' (the public code's column name), because 'flat' means the bare floor."""
    return "rough_flat" if t == TerrainType.FLAT else t.name.lower()


TERRAIN_CHOICES = ("flat", "mixed") + tuple(terrain_name(t) for t in TerrainType)
"""'flat': floor plane only, no camera. 'mixed': the curriculum's mix of all tile types.
A type name (e.g. 'stairs_up', 'rough_flat' for the flat tile): every env on that tile
type."""


def parse_terrain(name: str) -> TerrainType | None:
    """'mixed'/'all' -> None (the mix); a tile type's name (:func:`terrain_name`) -> its
    TerrainType. 'flat' (the bare floor, no tiles) is not a tile type: it raises, naming
    'rough_flat'."""
    key = name.strip().lower()
    if key in ("mixed", "all"):
        return None
    for t in TerrainType:
        if terrain_name(t) == key:
            return t
    if key == "flat":
        raise ValueError("terrain 'flat' is the bare floor, not a tile type; for the flat "
                         "tile (no obstacles, camera on) use 'rough_flat'")
    raise ValueError(f"unknown terrain {name!r}; choose one of {', '.join(TERRAIN_CHOICES)}")


def robot_tile_config(spec: RobotSpec, base: TileTerrainConfig | None = None) -> TileTerrainConfig:
    """The robot's tile geometry, curriculum mix and per-foot slot count (unless ``base`` sets
    one), from the spec's optional [terrain] table."""
    base = base if base is not None else TileTerrainConfig()
    table: dict[str, Any] = dict(spec.terrain)
    props = table.pop("proportions", None)
    per_foot = table.pop("slots_per_foot", None)
    if per_foot is not None and (not isinstance(per_foot, int) or isinstance(per_foot, bool)
                                 or per_foot < 0):
        raise RobotSpecError(f"robot {spec.name!r}: [terrain] slots_per_foot must be an integer "
                             f">= 0, got {per_foot!r}")
    fields = {f.name for f in dataclasses.fields(TerrainConfig)}
    unknown = sorted(set(table) - fields)
    if unknown:
        raise RobotSpecError(
            f"robot {spec.name!r}: unknown field(s) {unknown} in spec.toml [terrain]; "
            f"TerrainConfig has: {', '.join(sorted(fields))}")
    tiles = dataclasses.replace(base.tiles, **table)
    curriculum = base.curriculum
    if props is not None:
        names = {t.name for t in TerrainType}
        bad = sorted(set(props) - names)
        if bad:
            raise RobotSpecError(f"robot {spec.name!r}: unknown terrain type(s) {bad} in "
                                 f"[terrain.proportions]; types: {', '.join(sorted(names))}")
        curriculum = dataclasses.replace(
            curriculum, proportions=tuple(float(props.get(t.name, 0.0)) for t in TerrainType))
    if base.slots_per_foot is None and per_foot is not None:  # an explicit config value wins
        base = dataclasses.replace(base, slots_per_foot=per_foot)
    return dataclasses.replace(base, tiles=tiles, curriculum=curriculum)


def build_env(robot: str, terrain: str = "flat", physics: PhysicsConfig | None = None,
              cfg: EnvConfig | None = None, tile: TileTerrainConfig | None = None,
              level: int | None = None, curriculum: bool | None = None) -> LocomotionEnv:
    """Env for ``robot`` on ``terrain`` (see TERRAIN_CHOICES).

    ``level`` sets the first level; ``curriculum`` switches promotion/demotion (default on).
    """
    spec = load_spec(robot)
    cfg = cfg if cfg is not None else EnvConfig()
    cfg = dataclasses.replace(cfg, physics=physics or cfg.physics)
    if terrain == "flat":
        return LocomotionEnv(cfg, spec)
    tcfg = robot_tile_config(spec, tile)
    tcfg = dataclasses.replace(tcfg, fixed_type=parse_terrain(terrain))
    if level is not None:
        tcfg = dataclasses.replace(tcfg, initial_level=level)
    if curriculum is not None:
        tcfg = dataclasses.replace(tcfg, curriculum_enabled=curriculum)
    return LocomotionEnv(cfg, spec, terrain=TileTerrainHooks(tcfg, far=spec.camera.far))
