"""The box-tile terrains of :mod:`viploco.terrain` as env hooks (physics, depth, scan, curriculum).

Physics sees a **streaming window**: before every policy step the ``physics_slots``
terrain boxes nearest the base (by horizontal distance to the box footprint) are
written into the MJX model's terrain geoms (per-env ``geom_pos/size/quat``), and the
floor plane is moved to the tile's ``ground_z``. MJX evaluates every candidate geom
pair at every substep (no useful broad phase), so contact cost grows with the number
of terrain geoms; the window keeps it at ``physics_slots`` whatever the tile holds,
while the depth camera, scan dots and feet-edge test read the whole tile.
The window must cover everything a foot or the body can reach within one policy step:
with 0.3 m stair treads, 6 slots span about ±0.9 m around the base.

With feet-only solver contacts (the training default) each foot instead gets its own
``slots_per_foot`` slots, filled with the boxes nearest that foot (3-D distance) and
colliding with that foot alone (``viploco.robots.model``: collision bits per foot). The
solver then sees nf x (1 + slots_per_foot) candidate pairs instead of nf x (1 + 6).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from mujoco import mjx

from viploco.robots.model import RobotIndex
from viploco.sensing.camera import camera_pose
from viploco.sensing.depth import (
    DepthConfig,
    apply_noise,
    drop_frames,
    normalize_depth,
    render_depth,
)
from viploco.sensing.scandots import ScanConfig, scan_dots
from viploco.terrain import queries
from viploco.terrain.curriculum import CurriculumConfig, update_levels
from viploco.terrain.tiles import Terrain, TerrainConfig, generate, spawn_pose
from viploco.terrain.types import NUM_LEVELS, TerrainType

DEFAULT_SLOTS_PER_FOOT = 3
"""Per-foot slots when neither the config nor the robot's spec says. 3: no Go1 foot touched a
box outside its slots in the coverage rollout of the built-in policy (every tile type, levels
0/5/9; 2 missed 0.8 % of foot contacts on discrete tiles, a foot on the corner of three
cells); on random foot placements 3 misses 0.2 % (Go1) to 0.8 % (TronA1-W's 0.127 m wheels)
on discrete tiles and nothing elsewhere, 4 misses nothing (experiments/results/cpu_foot_slots/)."""


@dataclasses.dataclass(frozen=True)
class TileTerrainConfig:
    """How envs get their tiles and what the sensors see."""

    tiles: TerrainConfig = TerrainConfig()
    curriculum: CurriculumConfig = CurriculumConfig()
    fixed_type: TerrainType | None = None
    """Every env on this type (evaluation, single-type training); None = the curriculum mix."""
    initial_level: int = 0
    """Level of the first episode (all envs start at 0 in the paper)."""
    curriculum_enabled: bool = True
    """Promote/demote levels at every reset; off for evaluation at a fixed level."""
    physics_slots: int = 6
    """Terrain boxes the physics sees at once (shared streaming window, nearest the base)."""
    slots_per_foot: int | None = None
    """With feet-only solver contacts (``PhysicsConfig.collide_*_bodies`` False): boxes
    streamed for each foot, nearest that foot, colliding with it alone; replaces the shared
    window (0 = always the shared window). None: the robot's choice (``slots_per_foot`` in
    its spec.toml ``[terrain]``), else :data:`DEFAULT_SLOTS_PER_FOOT`. Bodies colliding in
    the solver (evaluation's full contacts) always use the shared window."""
    edge_margin: float = 0.05
    """Horizontal distance to a box's top edge within which a foot is 'on an edge' [m]."""
    edge_low_margin: float = 0.2
    """Reach of the edge band on a riser's or drop's lower side [m] (the public mask's
    0.15-0.25 m; ``viploco.terrain.queries.on_edge``)."""
    depth: DepthConfig = DepthConfig()
    scan: ScanConfig = ScanConfig()

    def __post_init__(self) -> None:
        if self.physics_slots < 1:
            raise ValueError("TileTerrainConfig.physics_slots must be >= 1")
        if self.slots_per_foot is not None and self.slots_per_foot < 0:
            raise ValueError("TileTerrainConfig.slots_per_foot must be >= 0 (0 = shared window) "
                             "or None (the robot's choice)")
        if self.edge_margin < 0 or self.edge_low_margin < 0:
            raise ValueError("TileTerrainConfig.edge_margin and edge_low_margin must be >= 0 [m]")
        if not 0 <= self.initial_level < NUM_LEVELS:
            raise ValueError(f"TileTerrainConfig.initial_level must be in 0..{NUM_LEVELS - 1}")


def nearest_boxes(terrain: Terrain, base_pos: jax.Array, k: int) -> jax.Array:
    """(k,) indices of the active boxes nearest ``base_pos`` horizontally (footprint distance)."""
    local = jnp.einsum("kji,kj->ki", terrain.box_rot, base_pos[None] - terrain.box_center)
    # Horizontal footprint distance in the box frame (pitched boxes: x/y axes near-horizontal).
    gap = jnp.maximum(jnp.abs(local[:, :2]) - terrain.box_half[:, :2], 0.0)
    dist = jnp.where(terrain.box_active, jnp.sum(gap * gap, axis=-1), jnp.inf)
    _, idx = jax.lax.top_k(-dist, k)
    return idx


def nearest_boxes_3d(terrain: Terrain, points: jax.Array, k: int) -> jax.Array:
    """(n, k) indices of the active boxes nearest each of ``points (n, 3)`` (3-D distance from
    the point to the box volume), nearest first."""
    _, idx = jax.lax.top_k(-queries.box_distance(terrain, points), k)
    return idx


class TileTerrainHooks:
    """Env hooks (see :class:`viploco.env.terrain_hooks.TerrainHooks`) for box tiles."""

    def __init__(self, cfg: TileTerrainConfig, far: float) -> None:
        self.cfg = cfg
        self.depth_cfg = dataclasses.replace(cfg.depth, far=far)
        self.physics_slots = cfg.physics_slots
        self.slots_per_foot = (cfg.slots_per_foot if cfg.slots_per_foot is not None
                               else DEFAULT_SLOTS_PER_FOOT)
        self.depth_shape = (self.depth_cfg.height, self.depth_cfg.width)
        probs = jnp.asarray(cfg.curriculum.proportions)
        self._logits = jnp.log(jnp.maximum(probs, 1e-12))

    def initial(self, key: jax.Array) -> Terrain:
        """First tile: the fixed type, or a type drawn from the curriculum proportions (the
        public code assigns columns by env index; a draw per env has the same mix in
        expectation and needs no env index). The type is kept for the env's lifetime."""
        k_type, k_tile = jax.random.split(key)
        if self.cfg.fixed_type is not None:
            ttype = jnp.asarray(int(self.cfg.fixed_type), jnp.int32)
        else:
            ttype = jax.random.categorical(k_type, self._logits).astype(jnp.int32)
        return generate(ttype, self.cfg.initial_level, k_tile, self.cfg.tiles)

    def spawn(self, terrain: Terrain, key: jax.Array) -> jax.Array:
        return spawn_pose(terrain, key, self.cfg.tiles)

    def heading_mode(self, terrain: Terrain) -> jax.Array:
        return terrain.terrain_type != TerrainType.FLAT

    def level(self, terrain: Terrain) -> jax.Array:
        return terrain.level

    def apply_physics(self, sys: mjx.Model, terrain: Terrain, base_pos: jax.Array,
                      feet_pos: jax.Array, index: RobotIndex) -> mjx.Model:
        g = index.terrain_geoms
        owner = index.terrain_slot_foot
        if len(owner) and owner[0] >= 0:  # per-foot slots (static layout, foot-major)
            per_foot = len(owner) // feet_pos.shape[0]
            idx = nearest_boxes_3d(terrain, feet_pos, per_foot).reshape(-1)
        else:
            idx = nearest_boxes(terrain, base_pos, len(g))
        pos = sys.geom_pos.at[g].set(terrain.box_center[idx])
        pos = pos.at[index.floor_geom, 2].set(terrain.ground_z)
        size = sys.geom_size.at[g].set(terrain.box_half[idx])
        quat = sys.geom_quat.at[g].set(terrain.box_quat[idx])
        return sys.tree_replace({"geom_pos": pos, "geom_size": size, "geom_quat": quat})

    def feet_on_edge(self, terrain: Terrain, feet_pos: jax.Array) -> jax.Array:
        return queries.on_edge(terrain, feet_pos, margin=self.cfg.edge_margin,
                               low_margin=self.cfg.edge_low_margin)

    def touches(self, terrain: Terrain, points: jax.Array, radius: jax.Array) -> jax.Array:
        return queries.touches(terrain, points, radius)

    def constraint_active(self, terrain: Terrain, min_level: int) -> jax.Array:
        t = terrain.terrain_type
        return (terrain.level >= min_level) & ((t == TerrainType.GAP) | (t == TerrainType.CLIMB))

    def cheat_active(self, terrain: Terrain) -> jax.Array:
        return terrain.terrain_type != TerrainType.FLAT

    def scan(self, terrain: Terrain, base_pos: jax.Array, yaw: jax.Array,
             height_norm: float) -> jax.Array:
        return scan_dots(terrain, base_pos, yaw, height_norm, self.cfg.scan)

    def depth(self, terrain: Terrain, base_pos: jax.Array, base_quat: jax.Array,
              pitch: jax.Array, mount_pos: jax.Array, far: float, key: jax.Array,
              previous: jax.Array) -> jax.Array:
        cam_pos, cam_rot = camera_pose(base_pos, base_quat, mount_pos, pitch)
        c = self.depth_cfg
        k_pixels, k_frame = jax.random.split(key)
        metric = apply_noise(render_depth(terrain, cam_pos, cam_rot, c), k_pixels, c)
        image = normalize_depth(metric, far)
        if c.frame_drop_prob > 0.0:  # on the normalised image: ``previous`` is the held one
            image = drop_frames(image, k_frame, c.frame_drop_prob, previous)
        return image

    def next_episode(self, terrain: Terrain, walked: jax.Array, commanded: jax.Array,
                     key: jax.Array) -> Terrain:
        k_level, k_tile = jax.random.split(key)
        level = terrain.level
        if self.cfg.curriculum_enabled:
            level = update_levels(level, walked, commanded, k_level, self.cfg.curriculum)
        ttype = (int(self.cfg.fixed_type) if self.cfg.fixed_type is not None
                 else terrain.terrain_type)
        return generate(ttype, level, k_tile, self.cfg.tiles)
