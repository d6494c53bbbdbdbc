"""Per-env terrain tiles: ``NB`` oriented boxes plus a ground plane (fact sheet section C).

Every env is its own simulation, so every tile sits at the origin and the tile frame is the
world frame of that env: x forward (the robot spawns near x = 0 facing +x and is commanded
along +x), y left, z up. The public code's pyramids and rings (slopes, stairs) become straight
1-D versions along x with the same angles, rises and treads; the corridor terrains (gap,
climb, tilt, crawl) are corridors of boxes over a void (``ground_z = -void_depth``).

Layout along x (defaults; every number is a :class:`TerrainConfig` field):

* all types: a flat spawn platform up to ``platform_end`` = 1.5 m (the public 3 m platform
  centred on the spawn point); the last floor box runs out to ``runout_x`` so that an
  episode does not end by walking off the tile;
* SLOPE: an up ramp of run ``slope_run`` then a down ramp, slope ``0.4 d`` (rise / run);
* STAIRS_UP / STAIRS_DOWN: ``stair_steps`` steps of tread 0.30 m and the per-level rise;
* GAP: ground segments with gaps of the per-level width starting at x = 2 and 5;
* CLIMB: two blocks of height ``0.6 d`` starting at x = 2 and 5 across a 5 m corridor;
* TILT: two slots (left and right wall boxes, 1 m tall) starting at x = 2 and 5;
* CRAWL: one bar starting at x = 2;
* DISCRETE: random rectangular blocks of 1-2 m beyond the platform.

Rough noise (public: +-5 cm on a 0.2 m grid) is approximated by ``rough_boxes`` low bumps
(boxes 0.2-0.5 m wide protruding 1-5 cm from the local surface, pitched on ramps) on the
types the public code adds noise to (slope, gap, climb, discrete, quadruped rough-flat).
Bumps are positive only (no pits) and never marked as edges.

Box slots that a type does not use are parked at ``z = PARKED_Z`` with a tiny size and
``box_active = False``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from viploco.terrain import queries
from viploco.terrain.types import NUM_LEVELS, NUM_TYPES, TerrainType, difficulty

PARKED_Z: float = -100.0
"""Centre height [m] of parked (inactive) box slots."""
PARKED_HALF: float = 0.01
"""Half extent [m] of parked box slots."""
_MIN_HEIGHT: float = 1e-3
"""Obstacles lower than this [m] (e.g. level-0 climb blocks) are deactivated."""


@struct.dataclass
class Terrain:
    """One env's tile (a batch of tiles adds a leading axis ``B`` to every field).

    Boxes are solid; the ground plane is the half-space ``z <= ground_z``.
    """

    box_center: jax.Array
    """(NB, 3) box centres [m]."""
    box_half: jax.Array
    """(NB, 3) box half extents along the box axes [m]."""
    box_rot: jax.Array
    """(NB, 3, 3) rotation box -> world (columns are the box axes)."""
    box_quat: jax.Array
    """(NB, 4) the same rotation as a quaternion (w, x, y, z), for MJX ``geom_quat``."""
    box_active: jax.Array
    """(NB,) bool, False for parked slots."""
    box_edge: jax.Array
    """(NB,) bool, True where the box's top-face boundary counts as an edge (feet_edge)."""
    ground_z: jax.Array
    """() ground-plane height [m] (0, or -void_depth on corridor tiles)."""
    terrain_type: jax.Array
    """() int32 :class:`TerrainType`."""
    level: jax.Array
    """() int32 difficulty level 0..9."""
    spawn: jax.Array
    """(3,) nominal spawn point [m]: (0, 0, surface height there)."""
    goal_x: jax.Array
    """() x [m] beyond the last obstacle (and >= ``min_goal_x``): reaching it = success."""

    @property
    def num_boxes(self) -> int:
        return self.box_center.shape[-2]


@dataclasses.dataclass(frozen=True)
class TerrainConfig:
    """Tile geometry. d = level / 10. Defaults are the quadruped (Go1, TRON1) values.

    Fields that differ for bipeds (see :func:`biped_terrain`): ``rough_flat``,
    ``tilt_slot_base``, ``crawl_bottom_base``, ``crawl_bar_height``.
    """

    num_boxes: int = 16
    """NB box slots per tile: max structural boxes over the types (DISCRETE 10, STAIRS 9)
    plus room for rough bumps."""
    void_depth: float = 5.0
    """Depth [m] of the void around corridor tiles (public: -1000 units = -5 m)."""

    # --- tile extent -------------------------------------------------------------------------
    x_min: float = -2.0
    """Back end of the tile [m]."""
    x_max: float = 8.0
    """Front end of the featured part of the tile [m] (bumps, discrete blocks)."""
    runout_x: float = 64.0
    """Front end [m] of the last floor box (the tile's run-out; Cassie: 2.8 m/s * 20 s)."""
    half_width: float = 4.0
    """Half width [m] of open tiles' boxes (slope ramps, stairs; public tile is 8 m)."""
    corridor_width: float = 5.0
    """Width [m] of the climb/tilt/crawl corridors (VIP adds a 5 m corridor with void)."""
    platform_end: float = 1.5
    """x [m] where the flat spawn platform ends (public 3 m platform centred on the spawn)."""

    # --- spawn and goal ----------------------------------------------------------------------
    spawn_xy_noise: float = 1.0
    """Spawn x and y ~ U(+-noise) [m] (fact sheet B; y = 0 on tilt and gap)."""
    min_goal_x: float = 4.0
    """Smallest goal_x [m] (the curriculum's promote distance)."""
    goal_margin: float = 0.5
    """goal_x = end of the last obstacle + this [m]."""

    # --- rough noise as bumps ----------------------------------------------------------------
    rough_boxes: int = 12
    """Bumps per tile where the public code adds rough noise (capped by the free slots)."""
    rough_flat: bool = True
    """Whether the FLAT (rough-flat) tile gets bumps (quadruped yes, biped no)."""
    rough_height: tuple[float, float] = (0.01, 0.05)
    """Bump protrusion range above the local surface [m] (public noise amplitude 0.05)."""
    rough_size: tuple[float, float] = (0.2, 0.5)
    """Bump edge-length range [m] (public noise grid 0.2 m)."""
    rough_half_width: float = 2.0
    """Bumps are placed within |y| <= this on open tiles [m] (corridors: the corridor)."""

    # --- slope -------------------------------------------------------------------------------
    slope_per_difficulty: float = 0.4
    """Slope s = 0.4 d (rise over run)."""
    slope_run: float = 2.5
    """Horizontal run [m] of the up ramp and of the down ramp."""

    # --- stairs ------------------------------------------------------------------------------
    stair_rise_per_level: tuple[float, ...] = (
        0.05, 0.065, 0.085, 0.10, 0.12, 0.14, 0.155, 0.175, 0.19, 0.21)
    """Step rise [m] per level: int((0.05 + 0.18 d) / 0.005) * 0.005."""
    stair_tread: float = 0.30
    """Tread [m] (public .30 + U(0, .04) truncates to .30 on the 0.1 m grid)."""
    stair_steps: int = 9
    """Number of rises (public rings: about 9)."""

    # --- discrete ----------------------------------------------------------------------------
    discrete_count: int = 10
    """Number of blocks (public: 20 rectangles on 8x8 m; here on ~6.5x4 m)."""
    discrete_height_base: float = 0.05
    discrete_height_per_difficulty: float = 0.2
    """Block height h = 0.05 + 0.2 d [m]; each block gets h/2 or h (public: +-h/2, +-h)."""
    discrete_size: tuple[float, float] = (1.0, 2.0)
    """Block edge-length range [m]."""
    discrete_half_width: float = 2.0
    """Blocks lie within |y| <= this [m]."""

    # --- gap ---------------------------------------------------------------------------------
    gap_width_per_level: tuple[float, ...] = (0.0, 0.1, 0.2, 0.2, 0.4, 0.5, 0.5, 0.6, 0.8, 0.9)
    """Gap width [m] per level: int(d / .1) * .1 evaluated in float64 (the public values)."""
    gap_corridor_width: tuple[float, float] = (1.0, 2.0)
    """Corridor width range [m], U(1, 2)."""
    gap_starts: tuple[float, float] = (2.0, 5.0)
    """x [m] where the two gaps begin."""

    # --- climb -------------------------------------------------------------------------------
    climb_height_per_difficulty: float = 0.6
    """Block height 0.6 d [m]."""
    climb_starts: tuple[float, float] = (2.0, 5.0)
    """x [m] where the two blocks begin."""
    climb_length: tuple[float, float] = (1.0, 1.2)
    """Block length range [m] along x (public [1, 2 + U(.2)])."""

    # --- tilt --------------------------------------------------------------------------------
    tilt_slot_base: float = 0.32
    tilt_slot_per_difficulty: float = 0.04
    """Slot width = base - 0.04 d [m] (quadruped base 0.32, biped 0.42)."""
    tilt_wall_height: float = 1.0
    """Wall height [m]."""
    tilt_length: tuple[float, float] = (0.4, 0.8)
    """Wall length range [m] along x, bx = .4 + .4 U (one draw per tile)."""
    tilt_starts: tuple[float, float] = (2.0, 5.0)
    """x [m] where the two slots begin."""

    # --- crawl -------------------------------------------------------------------------------
    crawl_bottom_base: float = 0.35
    crawl_bottom_per_difficulty: float = 0.15
    """Bar bottom = base - 0.15 d [m] (quadruped base 0.35, biped 0.75)."""
    crawl_bar_height: float = 1.0
    """Bar thickness [m] (quadruped 1.0, biped 1.2)."""
    crawl_length: tuple[float, float] = (0.2, 0.4)
    """Bar length range [m] along x, bx = .2 + .2 U."""
    crawl_width: float = 8.0
    """Bar width [m] along y."""
    crawl_start: float = 2.0
    """x [m] where the bar begins."""

    def __post_init__(self) -> None:
        if len(self.stair_rise_per_level) != NUM_LEVELS:
            raise ValueError(f"TerrainConfig.stair_rise_per_level needs {NUM_LEVELS} entries")
        if len(self.gap_width_per_level) != NUM_LEVELS:
            raise ValueError(f"TerrainConfig.gap_width_per_level needs {NUM_LEVELS} entries")
        need = max(_structural_boxes(self).values())
        if self.num_boxes < need:
            raise ValueError(
                f"TerrainConfig.num_boxes={self.num_boxes} is too small: the types need {need} "
                f"structural boxes ({_structural_boxes(self)}); raise num_boxes or lower "
                "stair_steps / discrete_count")
        if self.rough_boxes < 0:
            raise ValueError("TerrainConfig.rough_boxes must be >= 0")
        if not self.x_min < self.platform_end < self.x_max < self.runout_x:
            raise ValueError("TerrainConfig: need x_min < platform_end < x_max < runout_x")


def _structural_boxes(cfg: TerrainConfig) -> dict[str, int]:
    """Boxes each type needs before bumps."""
    return {"FLAT": 0, "SLOPE": 2, "STAIRS_UP": cfg.stair_steps,
            "STAIRS_DOWN": cfg.stair_steps, "GAP": 3, "CLIMB": 3, "TILT": 5, "CRAWL": 2,
            "DISCRETE": cfg.discrete_count}


def quadruped_terrain() -> TerrainConfig:
    """Go1 / TRON1 tiles (Vter): rough-flat has noise, tilt slot .32 - .04 d, crawl bar bottom
    .35 - .15 d and 1 m thick."""
    return TerrainConfig()


def biped_terrain() -> TerrainConfig:
    """Cassie tiles (VterB): flat rough-flat tile, tilt slot .42 - .04 d, crawl bar bottom
    .75 - .15 d and 1.2 m thick. Everything else as for the quadruped."""
    return TerrainConfig(rough_flat=False, tilt_slot_base=0.42, crawl_bottom_base=0.75,
                         crawl_bar_height=1.2)


# ------------------------------------------------------------------------------------------
# Building blocks
# ------------------------------------------------------------------------------------------

class _Boxes(NamedTuple):
    center: jax.Array  # (n, 3)
    half: jax.Array  # (n, 3)
    pitch: jax.Array  # (n,) rotation angle about +y [rad]; R = Ry(pitch)
    edge: jax.Array  # (n,) bool
    active: jax.Array  # (n,) bool


class _Region(NamedTuple):
    """A flat or pitched strip of surface that bumps may sit on."""

    x0: jax.Array | float  # start x [m]
    z0: jax.Array | float  # surface height at x0 [m]
    run: jax.Array | float  # horizontal length [m]
    angle: jax.Array | float  # surface angle (rise positive) [rad]
    half_y: jax.Array | float  # bumps within |y| <= half_y [m]


def _f(x: jax.Array | float) -> jax.Array:
    return jnp.asarray(x, jnp.float32)


class _Uniforms:
    """Hands out consecutive slices of one pre-drawn U(0, 1) vector (one PRNG call per tile
    keeps the compiled generator small)."""

    def __init__(self, values: jax.Array) -> None:
        self._values = values
        self._next = 0

    def take(self, n: int, lo: float = 0.0, hi: float = 1.0) -> jax.Array:
        """(n,) uniforms in [lo, hi)."""
        if self._next + n > self._values.shape[0]:
            raise ValueError("tile generator ran out of pre-drawn uniforms; raise _num_uniforms")
        out = self._values[self._next:self._next + n]
        self._next += n
        return lo + (hi - lo) * out

    def take1(self, lo: float = 0.0, hi: float = 1.0) -> jax.Array:
        """() uniform in [lo, hi)."""
        return self.take(1, lo, hi)[0]


def _num_uniforms(cfg: TerrainConfig) -> int:
    """Upper bound on the uniforms any type's builder takes."""
    return 5 * (cfg.num_boxes + cfg.discrete_count) + 8


def _aabb(x0, x1, y0, y1, z0, z1, *, edge: bool | jax.Array,
          active: jax.Array | bool = True) -> _Boxes:
    """Axis-aligned boxes from their extents [m]; scalars or (n,) arrays, broadcast."""
    lo = jnp.stack(jnp.broadcast_arrays(_f(x0), _f(y0), _f(z0)), axis=-1)
    hi = jnp.stack(jnp.broadcast_arrays(_f(x1), _f(y1), _f(z1)), axis=-1)
    lo, hi = jnp.atleast_2d(lo), jnp.atleast_2d(hi)
    n = lo.shape[0]
    return _Boxes(center=(lo + hi) / 2, half=jnp.abs(hi - lo) / 2, pitch=jnp.zeros((n,)),
                  edge=jnp.broadcast_to(jnp.asarray(edge, bool), (n,)),
                  active=jnp.broadcast_to(jnp.asarray(active, bool), (n,)))


def _ramp(x0, z0, run, angle, half_y, depth_below) -> _Boxes:
    """A box pitched about y whose top face is the strip from (x0, z0) rising at ``angle``
    [rad] over the horizontal ``run`` [m]. The strip's lower end must be on the ground
    (z = 0); the box reaches at least ``depth_below`` [m] under the ground below the strip."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    length = run / c
    top_rise = run * jnp.tan(angle)
    thick_half = 0.5 * (jnp.abs(top_rise) / c + depth_below)
    top_mid = jnp.stack([_f(x0) + run / 2, _f(0.0), _f(z0) + top_rise / 2])
    normal = jnp.stack([-s, _f(0.0), c])
    center = top_mid - thick_half * normal
    half = jnp.stack([length / 2, _f(half_y), thick_half])
    return _Boxes(center=center[None], half=half[None], pitch=jnp.reshape(-_f(angle), (1,)),
                  edge=jnp.zeros((1,), bool), active=jnp.ones((1,), bool))


def _bumps(u: _Uniforms, regions: Sequence[_Region], count: int,
           cfg: TerrainConfig) -> _Boxes:
    """``count`` low boxes; bump k sits on region k mod len(regions), fully inside it."""
    reg = [jnp.stack([_f(getattr(r, name)) for r in regions]) for name in _Region._fields]
    idx = np.arange(count) % len(regions)
    x0, z0, run, angle, half_y = (v[idx] for v in reg)
    ax = u.take(count, cfg.rough_size[0] / 2, cfg.rough_size[1] / 2)
    ay = u.take(count, cfg.rough_size[0] / 2, cfg.rough_size[1] / 2)
    protrusion = u.take(count, *cfg.rough_height)
    az = 0.5 * (protrusion + cfg.rough_height[1])  # reaches rough_height[1] below the surface
    margin = ax + az * jnp.abs(jnp.sin(angle))
    s = margin + u.take(count) * jnp.maximum(run - 2 * margin, 0.0)
    y = u.take(count, -1.0, 1.0) * jnp.maximum(half_y - ay, 0.0)
    base = jnp.stack([x0 + s, y, z0 + s * jnp.tan(angle)], axis=-1)
    normal = jnp.stack([-jnp.sin(angle), jnp.zeros_like(angle), jnp.cos(angle)], axis=-1)
    center = base + normal * (protrusion - az)[:, None]
    return _Boxes(center=center, half=jnp.stack([ax, ay, az], axis=-1), pitch=-angle,
                  edge=jnp.zeros((count,), bool), active=jnp.ones((count,), bool))


def _cat(parts: Sequence[_Boxes]) -> _Boxes:
    return _Boxes(*(jnp.concatenate([getattr(p, f) for p in parts]) for f in _Boxes._fields))


def _bump_count(structural: int, cfg: TerrainConfig) -> int:
    return min(cfg.rough_boxes, cfg.num_boxes - structural)


class _Layout(NamedTuple):
    boxes: _Boxes  # (n <= NB) slots
    ground_z: jax.Array
    goal_x: jax.Array


def _goal(cfg: TerrainConfig, obstacle_end: jax.Array | float) -> jax.Array:
    return jnp.maximum(_f(cfg.min_goal_x), _f(obstacle_end) + cfg.goal_margin)


def _with_bumps(structural: Sequence[_Boxes], u: _Uniforms, regions: Sequence[_Region],
                cfg: TerrainConfig, enabled: bool = True) -> _Boxes:
    n_struct = sum(p.center.shape[0] for p in structural)
    n_bumps = _bump_count(n_struct, cfg) if enabled else 0
    parts = list(structural)
    if n_bumps > 0:
        parts.append(_bumps(u, regions, n_bumps, cfg))
    if not parts:
        return _Boxes(jnp.zeros((0, 3)), jnp.zeros((0, 3)), jnp.zeros((0,)),
                      jnp.zeros((0,), bool), jnp.zeros((0,), bool))
    return _cat(parts)


# ------------------------------------------------------------------------------------------
# One pure function per terrain type: (level, uniforms, cfg) -> _Layout
# ------------------------------------------------------------------------------------------

def _flat(level: jax.Array, u: _Uniforms, cfg: TerrainConfig) -> _Layout:
    region = _Region(cfg.x_min, 0.0, cfg.x_max - cfg.x_min, 0.0, cfg.rough_half_width)
    boxes = _with_bumps([], u, [region], cfg, enabled=cfg.rough_flat)
    return _Layout(boxes, _f(0.0), _goal(cfg, cfg.min_goal_x - cfg.goal_margin))


def _slope(level: jax.Array, u: _Uniforms, cfg: TerrainConfig) -> _Layout:
    s = cfg.slope_per_difficulty * difficulty(level)
    angle = jnp.arctan(s)
    x0, run = cfg.platform_end, cfg.slope_run
    peak = run * s
    hw = cfg.half_width
    up = _ramp(x0, 0.0, run, angle, hw, 0.5)
    down = _ramp(x0 + run, peak, run, -angle, hw, 0.5)
    rw = cfg.rough_half_width
    regions = [_Region(cfg.x_min, 0.0, x0 - cfg.x_min, 0.0, rw),
               _Region(x0, 0.0, run, angle, rw),
               _Region(x0 + run, peak, run, -angle, rw),
               _Region(x0 + 2 * run, 0.0, max(cfg.x_max - (x0 + 2 * run), 0.0), 0.0, rw)]
    boxes = _with_bumps([up, down], u, regions, cfg)
    return _Layout(boxes, _f(0.0), _goal(cfg, x0 + 2 * run))


def _stair_rise(level: jax.Array, cfg: TerrainConfig) -> jax.Array:
    return jnp.asarray(cfg.stair_rise_per_level, jnp.float32)[level]


def _stairs_up(level: jax.Array, u: _Uniforms, cfg: TerrainConfig) -> _Layout:
    rise, tread, n = _stair_rise(level, cfg), cfg.stair_tread, cfg.stair_steps
    hw = cfg.half_width
    i = np.arange(n)
    x0 = cfg.platform_end + i * tread
    x1 = np.where(i < n - 1, x0 + tread, cfg.runout_x)
    steps = _aabb(x0, x1, -hw, hw, 0.0, (i + 1) * rise, edge=True)
    return _Layout(steps, _f(0.0), _goal(cfg, cfg.platform_end + n * tread))


def _stairs_down(level: jax.Array, u: _Uniforms, cfg: TerrainConfig) -> _Layout:
    rise, tread, n = _stair_rise(level, cfg), cfg.stair_tread, cfg.stair_steps
    hw = cfg.half_width
    i = np.arange(n)  # box 0 is the spawn platform, box i >= 1 the step i - 1 below it
    x0 = np.where(i == 0, cfg.x_min, cfg.platform_end + (i - 1) * tread)
    x1 = cfg.platform_end + i * tread
    steps = _aabb(x0, x1, -hw, hw, 0.0, (n - i) * rise, edge=True)
    last_drop = cfg.platform_end + (n - 1) * tread
    return _Layout(steps, _f(0.0), _goal(cfg, last_drop))


def _gap(level: jax.Array, u: _Uniforms, cfg: TerrainConfig) -> _Layout:
    g = jnp.asarray(cfg.gap_width_per_level, jnp.float32)[level]
    w = u.take1(*cfg.gap_corridor_width)
    hw = w / 2
    g1, g2 = cfg.gap_starts
    has_gap = g > _MIN_HEIGHT
    zb = -cfg.void_depth
    a_end = jnp.where(has_gap, g1, cfg.runout_x)
    segments = _aabb(jnp.stack([_f(cfg.x_min), g1 + g, g2 + g]),
                     jnp.stack([a_end, _f(g2), _f(cfg.runout_x)]), -hw, hw, zb, 0.0,
                     edge=True, active=jnp.stack([jnp.asarray(True), has_gap, has_gap]))
    regions = [_Region(cfg.x_min, 0.0, g1 - cfg.x_min, 0.0, hw),
               _Region(g1 + g, 0.0, g2 - g1 - g, 0.0, hw),
               _Region(g2 + g, 0.0, cfg.x_max - g2 - g, 0.0, hw)]
    boxes = _with_bumps([segments], u, regions, cfg)
    return _Layout(boxes, _f(zb), _goal(cfg, g2 + g))


def _corridor_floor(cfg: TerrainConfig) -> _Boxes:
    hw = cfg.corridor_width / 2
    return _aabb(cfg.x_min, cfg.runout_x, -hw, hw, -cfg.void_depth, 0.0, edge=False)


def _climb(level: jax.Array, u: _Uniforms, cfg: TerrainConfig) -> _Layout:
    height = cfg.climb_height_per_difficulty * difficulty(level)
    lengths = u.take(2, *cfg.climb_length)
    hw = cfg.corridor_width / 2
    on = height > _MIN_HEIGHT
    starts = np.asarray(cfg.climb_starts)
    blocks = _aabb(starts, starts + lengths, -hw, hw, 0.0, height, edge=True, active=on)
    (s1, s2), lmax = cfg.climb_starts, cfg.climb_length[1]
    regions = [_Region(cfg.x_min, 0.0, s1 - cfg.x_min, 0.0, hw),
               _Region(s1 + lmax, 0.0, s2 - s1 - lmax, 0.0, hw),
               _Region(s2 + lmax, 0.0, cfg.x_max - s2 - lmax, 0.0, hw)]
    boxes = _with_bumps([_corridor_floor(cfg), blocks], u, regions, cfg)
    return _Layout(boxes, _f(-cfg.void_depth), _goal(cfg, s2 + lengths[1]))


def _tilt(level: jax.Array, u: _Uniforms, cfg: TerrainConfig) -> _Layout:
    slot = cfg.tilt_slot_base - cfg.tilt_slot_per_difficulty * difficulty(level)
    bx = u.take1(*cfg.tilt_length)
    hw, top = cfg.corridor_width / 2, cfg.tilt_wall_height
    x0 = np.repeat(np.asarray(cfg.tilt_starts), 2)  # (left, right) wall per slot
    side = np.tile(np.array([1.0, -1.0]), len(cfg.tilt_starts))
    walls = _aabb(x0, x0 + bx, side * slot / 2, side * hw, 0.0, top, edge=False)
    boxes = _cat([_corridor_floor(cfg), walls])
    return _Layout(boxes, _f(-cfg.void_depth), _goal(cfg, cfg.tilt_starts[1] + bx))


def _crawl(level: jax.Array, u: _Uniforms, cfg: TerrainConfig) -> _Layout:
    bottom = cfg.crawl_bottom_base - cfg.crawl_bottom_per_difficulty * difficulty(level)
    bx = u.take1(*cfg.crawl_length)
    x0, hy = cfg.crawl_start, cfg.crawl_width / 2
    bar = _aabb(x0, x0 + bx, -hy, hy, bottom, bottom + cfg.crawl_bar_height, edge=False)
    boxes = _cat([_corridor_floor(cfg), bar])
    return _Layout(boxes, _f(-cfg.void_depth), _goal(cfg, x0 + bx))


def _discrete(level: jax.Array, u: _Uniforms, cfg: TerrainConfig) -> _Layout:
    n = cfg.discrete_count
    h = cfg.discrete_height_base + cfg.discrete_height_per_difficulty * difficulty(level)
    smin, smax = cfg.discrete_size
    sx = u.take(n, smin, smax)
    sy = u.take(n, smin, smax)
    x0 = cfg.platform_end + u.take(n) * (cfg.x_max - cfg.platform_end - sx)
    hw = cfg.discrete_half_width
    y0 = -hw + u.take(n) * jnp.maximum(2 * hw - sy, 0.0)
    top = h * jnp.where(u.take(n) < 0.5, 1.0, 0.5)
    blocks = _aabb(x0, x0 + sx, y0, y0 + sy, 0.0, top, edge=True)
    region = _Region(cfg.x_min, 0.0, cfg.x_max - cfg.x_min, 0.0, cfg.rough_half_width)
    boxes = _with_bumps([blocks], u, [region], cfg)  # bumps inside blocks are buried
    return _Layout(boxes, _f(0.0), _goal(cfg, cfg.x_max))


_BUILDERS: dict[TerrainType, Callable[[jax.Array, _Uniforms, TerrainConfig], _Layout]] = {
    TerrainType.FLAT: _flat,
    TerrainType.SLOPE: _slope,
    TerrainType.STAIRS_UP: _stairs_up,
    TerrainType.STAIRS_DOWN: _stairs_down,
    TerrainType.GAP: _gap,
    TerrainType.CLIMB: _climb,
    TerrainType.TILT: _tilt,
    TerrainType.CRAWL: _crawl,
    TerrainType.DISCRETE: _discrete,
}
assert list(_BUILDERS) == list(TerrainType) and len(_BUILDERS) == NUM_TYPES


# ------------------------------------------------------------------------------------------
# Public API
# ------------------------------------------------------------------------------------------

def pitch_rotation(pitch: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Rotation about +y by ``pitch`` [rad] as (R (..., 3, 3), quat (..., 4) w, x, y, z)."""
    c, s = jnp.cos(pitch), jnp.sin(pitch)
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    rot = jnp.stack([jnp.stack([c, z, s], -1), jnp.stack([z, o, z], -1),
                     jnp.stack([-s, z, c], -1)], -2)
    quat = jnp.stack([jnp.cos(pitch / 2), z, jnp.sin(pitch / 2), z], -1)
    return rot, quat


def _padded(layout: _Layout, cfg: TerrainConfig, name: str) -> tuple[jax.Array, ...]:
    b, nb = layout.boxes, cfg.num_boxes
    n = b.center.shape[0]
    if n > nb:
        raise ValueError(f"{name} tile needs {n} boxes > TerrainConfig.num_boxes={nb}; "
                         "raise num_boxes")
    pad = nb - n
    active = jnp.concatenate([b.active, jnp.zeros((pad,), bool)])
    center = jnp.concatenate([b.center, jnp.zeros((pad, 3))])
    half = jnp.concatenate([b.half, jnp.ones((pad, 3))])
    pitch = jnp.concatenate([b.pitch, jnp.zeros((pad,))])
    edge = jnp.concatenate([b.edge, jnp.zeros((pad,), bool)])
    parked = jnp.array([0.0, 0.0, PARKED_Z])
    center = jnp.where(active[:, None], center, parked)
    half = jnp.where(active[:, None], half, PARKED_HALF)
    pitch = jnp.where(active, pitch, 0.0)
    edge = edge & active
    return (center.astype(jnp.float32), half.astype(jnp.float32), pitch.astype(jnp.float32),
            edge, active, layout.ground_z.astype(jnp.float32),
            layout.goal_x.astype(jnp.float32))


def _terrain(center: jax.Array, half: jax.Array, pitch: jax.Array, edge: jax.Array,
             active: jax.Array, ground_z: jax.Array, goal_x: jax.Array, terrain_type: jax.Array,
             level: jax.Array) -> Terrain:
    rot, quat = pitch_rotation(pitch)
    spawn_z = queries.surface_height_arrays(center, half, rot, active, ground_z,
                                            jnp.zeros((2,)))
    return Terrain(box_center=center, box_half=half, box_rot=rot, box_quat=quat,
                   box_active=active, box_edge=edge, ground_z=ground_z,
                   terrain_type=jnp.asarray(terrain_type, jnp.int32),
                   level=jnp.asarray(level, jnp.int32),
                   spawn=jnp.stack([_f(0.0), _f(0.0), spawn_z]), goal_x=goal_x)


def generate(terrain_type: jax.Array | int, level: jax.Array | int, key: jax.Array,
             cfg: TerrainConfig) -> Terrain:
    """Build one tile. Pure, jittable and vmappable with traced ``terrain_type`` and ``level``.

    Args:
      terrain_type: () int, a :class:`TerrainType`. A Python int / TerrainType builds only
        that type (no switch; smaller compiled code); a traced value selects among all types.
      level: () int, clipped to 0..9.
      key: PRNG key (corridor widths, block lengths, bumps, discrete blocks).
      cfg: tile geometry (static).
    """
    lv = jnp.clip(jnp.asarray(level, jnp.int32), 0, NUM_LEVELS - 1)
    uniforms = jax.random.uniform(key, (_num_uniforms(cfg),))
    if isinstance(terrain_type, int):
        tt = TerrainType(terrain_type)
        arrays = _padded(_BUILDERS[tt](lv, _Uniforms(uniforms), cfg), cfg, tt.name)
    else:
        branches = [
            (lambda lv_, u_, fn=fn, name=tt.name: _padded(fn(lv_, _Uniforms(u_), cfg), cfg,
                                                          name))
            for tt, fn in _BUILDERS.items()
        ]
        arrays = jax.lax.switch(jnp.asarray(terrain_type, jnp.int32), branches, lv, uniforms)
    return _terrain(*arrays, terrain_type=terrain_type, level=lv)


def from_boxes(center: jax.Array, half: jax.Array, ground_z: float | jax.Array = 0.0, *,
               pitch: jax.Array | None = None, edge: jax.Array | None = None,
               num_boxes: int | None = None, terrain_type: int = TerrainType.FLAT,
               level: int = 0, goal_x: float = 4.0) -> Terrain:
    """A tile from explicit boxes (tests, tools): ``center``/``half`` (n, 3) [m], optional
    ``pitch`` (n,) [rad] about +y and ``edge`` (n,) bool (default True); parked slots pad the
    tile to ``num_boxes`` (default n)."""
    center, half = _f(center).reshape(-1, 3), _f(half).reshape(-1, 3)
    n = center.shape[0]
    nb = n if num_boxes is None else num_boxes
    if nb < n:
        raise ValueError(f"from_boxes: {n} boxes do not fit num_boxes={nb}")
    pad = nb - n
    active = jnp.arange(nb) < n
    parked = jnp.array([0.0, 0.0, PARKED_Z])
    center = jnp.concatenate([center, jnp.broadcast_to(parked, (pad, 3))])
    half = jnp.concatenate([half, jnp.full((pad, 3), PARKED_HALF)])
    pitch = jnp.zeros((n,)) if pitch is None else _f(pitch).reshape(n)
    edge = jnp.ones((n,), bool) if edge is None else jnp.asarray(edge, bool).reshape(n)
    return _terrain(center, half, jnp.concatenate([pitch, jnp.zeros((pad,))]),
                    jnp.concatenate([edge, jnp.zeros((pad,), bool)]), active, _f(ground_z),
                    _f(goal_x), terrain_type, level)


def spawn_pose(terrain: Terrain, key: jax.Array, cfg: TerrainConfig) -> jax.Array:
    """(3,) spawn position [m]: x, y ~ U(+-spawn_xy_noise) (y = 0 on tilt and gap tiles),
    z = terrain surface height there (add the robot's nominal base height yourself)."""
    xy = jax.random.uniform(key, (2,), minval=-cfg.spawn_xy_noise, maxval=cfg.spawn_xy_noise)
    centred = (terrain.terrain_type == TerrainType.TILT) | (terrain.terrain_type
                                                            == TerrainType.GAP)
    xy = xy.at[1].set(jnp.where(centred, 0.0, xy[1]))
    return jnp.concatenate([xy, queries.surface_height(terrain, xy)[None]])
