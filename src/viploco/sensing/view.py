"""Pictures of what a robot sees at spawn: tile height map, scan dots, camera rays, depth.

Two steps, so that the expensive part runs once under ``jit``:

1. :func:`spawn_arrays` (pure JAX, jittable): from one env's terrain and base pose, the
   tile's height map on a grid, the scan-dot positions and the world point seen by every
   depth pixel.
2. :func:`collect` packs those arrays, the env state and the robot's stick figure into a
   :class:`SpawnView` (numpy); :func:`draw_view` / :func:`draw_montage` turn views into
   matplotlib figures and :func:`save_npz` writes the raw arrays.

Used by ``viploco-view`` (:mod:`viploco.cli.view`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from viploco.sensing.camera import camera_pose, quat_to_rot
from viploco.sensing.depth import DepthConfig, ray_directions
from viploco.sensing.scandots import ScanConfig, scan_points
from viploco.terrain.queries import surface_height
from viploco.terrain.tiles import Terrain
from viploco.terrain.types import TerrainType

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


@dataclasses.dataclass(frozen=True)
class ViewConfig:
    """Extent and sampling of the pictures."""

    x_range: tuple[float, float] = (-2.0, 8.0)
    """Tile x extent shown [m] (the featured part of a tile)."""
    y_range: tuple[float, float] = (-3.0, 3.0)
    """Tile y extent shown [m]."""
    resolution: float = 0.025
    """Height-map grid spacing [m]."""

    def __post_init__(self) -> None:
        if not (self.x_range[0] < self.x_range[1] and self.y_range[0] < self.y_range[1]):
            raise ValueError("ViewConfig: x_range and y_range must be (low, high) with low < high")
        if self.resolution <= 0:
            raise ValueError("ViewConfig: resolution must be > 0 [m]")

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        """(nx,), (ny,) grid coordinates [m], both ends included."""
        nx = int(round((self.x_range[1] - self.x_range[0]) / self.resolution)) + 1
        ny = int(round((self.y_range[1] - self.y_range[0]) / self.resolution)) + 1
        return (np.linspace(*self.x_range, nx, dtype=np.float32),
                np.linspace(*self.y_range, ny, dtype=np.float32))


def height_map(terrain: Terrain, x: jax.Array, y: jax.Array) -> jax.Array:
    """(ny, nx) surface height [m] at the grid points (x[j], y[i]) (row = y, column = x)."""
    gx, gy = jnp.meshgrid(x, y, indexing="xy")
    return surface_height(terrain, jnp.stack([gx, gy], axis=-1))


def pixel_points(depth_m: jax.Array, cam_pos: jax.Array, cam_rot: jax.Array,
                 cfg: DepthConfig) -> jax.Array:
    """(H, W, 3) world point at each pixel's depth [m] along its ray (the hit point, or the
    point at the far clip for rays that hit nothing within ``far``)."""
    dirs = ray_directions(cfg)  # (H, W, 3), x = 1: depth along the optical axis = ray parameter
    return cam_pos + jnp.einsum("ij,hwj->hwi", cam_rot, dirs * depth_m[..., None])


def spawn_arrays(terrain: Terrain, base_pos: jax.Array, base_quat: jax.Array,
                 camera_pitch: jax.Array, depth: jax.Array, mount_pos: jax.Array,
                 depth_cfg: DepthConfig, scan_cfg: ScanConfig, x: jax.Array,
                 y: jax.Array) -> dict[str, jax.Array]:
    """Arrays for a picture of one env (pure, jittable).

    Args:
      terrain: the env's tile.
      base_pos: (3,) base position [m]; base_quat: (4,) (w, x, y, z).
      camera_pitch: () camera pitch of the episode [rad] (``EnvInfo.camera_pitch``).
      depth: (H, W) the env's normalised depth image, in [-0.5, 0.5].
      mount_pos: (3,) camera mount in the base frame [m].
      x, y: (nx,), (ny,) height-map grid [m].

    Returns a dict: ``heights (ny, nx)`` [m], ``scan_points (187, 3)`` [m] (z = base z),
    ``cam_pos (3,)``, ``cam_rot (3, 3)``, ``depth_m (H, W)`` [m], ``pixel_points (H, W, 3)``.
    """
    rot = quat_to_rot(base_quat)
    yaw = jnp.arctan2(rot[1, 0], rot[0, 0])
    cam_pos, cam_rot = camera_pose(base_pos, base_quat, mount_pos, camera_pitch)
    depth_m = (depth + 0.5) * depth_cfg.far
    return {
        "heights": height_map(terrain, x, y),
        "scan_points": scan_points(base_pos, yaw, scan_cfg),
        "cam_pos": cam_pos,
        "cam_rot": cam_rot,
        "depth_m": depth_m,
        "pixel_points": pixel_points(depth_m, cam_pos, cam_rot, depth_cfg),
    }


def robot_segments(model: mujoco.MjModel, qpos: np.ndarray,
                   foot_geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stick figure of the robot at ``qpos`` (CPU forward kinematics).

    Returns ``segments (S, 2, 3)`` [m] (parent body -> child body, and foot body -> foot geom
    centre) and ``feet (nf, 3)`` foot geom centres [m].
    """
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    segs = [(data.xpos[model.body_parentid[b]], data.xpos[b]) for b in range(1, model.nbody)
            if model.body_parentid[b] != 0]
    feet = np.array([data.geom_xpos[g] for g in foot_geoms])
    segs += [(data.xpos[model.geom_bodyid[g]], data.geom_xpos[g]) for g in foot_geoms]
    return np.asarray(segs, np.float32).reshape(-1, 2, 3), feet.astype(np.float32)


@dataclasses.dataclass(frozen=True)
class SpawnView:
    """Everything one picture shows (numpy arrays, one env)."""

    robot: str
    title: str
    """Terrain label, e.g. 'stairs_up level 5'."""
    x: np.ndarray
    """(nx,) height-map x axis [m]."""
    y: np.ndarray
    """(ny,) height-map y axis [m]."""
    heights: np.ndarray
    """(ny, nx) surface height [m] (row = y, column = x)."""
    ground_z: float
    """Ground-plane height [m] (-void_depth on corridor tiles)."""
    terrain_type: int
    level: int
    box_center: np.ndarray
    """(NB, 3) [m]."""
    box_half: np.ndarray
    """(NB, 3) [m]."""
    box_rot: np.ndarray
    """(NB, 3, 3) box -> world."""
    box_active: np.ndarray
    """(NB,) bool."""
    base_pos: np.ndarray
    """(3,) base position at spawn [m]."""
    base_quat: np.ndarray
    """(4,) base orientation (w, x, y, z)."""
    spawn_surface: np.ndarray
    """(3,) the surface point the robot was spawned above [m]."""
    scan: np.ndarray
    """(187,) scan-dot observation clip(z_base - height_norm - h, +-1) * 5."""
    scan_points: np.ndarray
    """(187, 3) scan-dot positions [m]."""
    depth: np.ndarray
    """(H, W) normalised depth in [-0.5, 0.5] (row 0 top, column 0 left)."""
    depth_m: np.ndarray
    """(H, W) metric depth along the optical axis [m], in [0, far]."""
    far: float
    """Depth far clip [m]."""
    cam_pos: np.ndarray
    """(3,) camera position [m]."""
    cam_rot: np.ndarray
    """(3, 3) camera -> world."""
    camera_pitch: float
    """Camera pitch of the episode [rad], positive looks down."""
    pixel_points: np.ndarray
    """(H, W, 3) world point at each pixel's depth [m]."""
    segments: np.ndarray
    """(S, 2, 3) robot stick figure [m]."""
    feet: np.ndarray
    """(nf, 3) foot centres [m]."""

    @property
    def yaw(self) -> float:
        r = np.asarray(quat_to_rot(jnp.asarray(self.base_quat)))
        return float(np.arctan2(r[1, 0], r[0, 0]))

    @property
    def void(self) -> np.ndarray:
        """(ny, nx) bool, grid points over the void (only where ground_z < 0)."""
        return (self.ground_z < -1e-3) & (self.heights <= self.ground_z + 1e-3)


def collect(env: Any, state: Any, arrays: dict[str, Any], robot: str, title: str) -> SpawnView:
    """A :class:`SpawnView` from a tile env, its (unbatched) state and :func:`spawn_arrays`'
    output (``arrays``; also holds the grid axes ``x`` and ``y``)."""
    t = jax.tree.map(np.asarray, state.info.terrain)
    qpos = np.asarray(state.data.qpos)
    segments, feet = robot_segments(env.mj_model, qpos, env.index.foot_geoms)
    a = {k: np.asarray(v) for k, v in arrays.items()}
    return SpawnView(
        robot=robot, title=title, x=a["x"], y=a["y"], heights=a["heights"],
        ground_z=float(t.ground_z), terrain_type=int(t.terrain_type), level=int(t.level),
        box_center=t.box_center, box_half=t.box_half, box_rot=t.box_rot,
        box_active=t.box_active, base_pos=qpos[0:3].copy(), base_quat=qpos[3:7].copy(),
        spawn_surface=np.asarray(state.info.origin), scan=np.asarray(state.obs.scan),
        scan_points=a["scan_points"], depth=np.asarray(state.obs.depth), depth_m=a["depth_m"],
        far=float(env.terrain.depth_cfg.far), cam_pos=a["cam_pos"], cam_rot=a["cam_rot"],
        camera_pitch=float(state.info.camera_pitch), pixel_points=a["pixel_points"],
        segments=segments, feet=feet)


def save_npz(view: SpawnView, path: str | Path) -> None:
    """Write the raw arrays of ``view`` (see :class:`SpawnView` for shapes and units)."""
    fields = {f.name: getattr(view, f.name) for f in dataclasses.fields(view)}
    np.savez_compressed(path, **{k: np.asarray(v) for k, v in fields.items()})


# ------------------------------------------------------------------------------------------
# Drawing
# ------------------------------------------------------------------------------------------

_VOID_RGB = (0.12, 0.12, 0.14)
_SCAN_RANGE = 5.0  # |scan| <= clip * scale


def _height_cmap() -> Any:
    import matplotlib as mpl

    return mpl.colormaps["YlOrBr"].with_extremes(bad=_VOID_RGB)


def _height_limits(view: SpawnView) -> tuple[float, float]:
    solid = view.heights[~view.void]
    lo, hi = (float(solid.min()), float(solid.max())) if solid.size else (0.0, 1.0)
    if hi - lo < 0.1:
        lo, hi = lo - 0.05, hi + 0.05
    return lo, hi


def _scan_limits(view: SpawnView) -> tuple[float, float]:
    lo, hi = float(view.scan.min()), float(view.scan.max())
    if hi - lo < 0.5:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.25, mid + 0.25
    return max(lo, -_SCAN_RANGE), min(hi, _SCAN_RANGE)


def convex_hull(points: np.ndarray) -> np.ndarray:
    """(m, 2) convex hull of ``points (n, 2)``, counter-clockwise, closed (first = last)."""
    pts = np.unique(np.asarray(points, np.float64), axis=0)
    if len(pts) < 3:
        return np.concatenate([pts, pts[:1]])

    def chain(seq: np.ndarray) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for p in seq:
            while len(out) >= 2:
                a, b = out[-2], out[-1]
                if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) > 0:
                    break
                out.pop()
            out.append(p)
        return out

    lower, upper = chain(pts), chain(pts[::-1])
    hull = np.array(lower[:-1] + upper[:-1])
    return np.concatenate([hull, hull[:1]])


def _footprint(view: SpawnView) -> np.ndarray:
    """(m, 2) closed outline (convex hull) of the points the depth pixels see, in xy."""
    return convex_hull(view.pixel_points.reshape(-1, 3)[:, :2])


def draw_top(ax: Axes, view: SpawnView, zoom: float | None = None, colorbar: bool = True,
             legend: bool = True, limits: tuple[float, float] | None = None) -> Any:
    """Top view: height map (void dark), scan dots coloured by value, camera footprint, robot
    stick figure, base position and heading; returns the height image (for a colour bar).

    ``zoom``: half-width [m] of a window around the base (None = the whole grid).
    ``colorbar`` adds the height colour bar (whole grid) or the scan-value colour bar (zoom).
    ``limits``: height colour range [m] (default: this view's range).
    """
    import matplotlib.pyplot as plt

    lo, hi = limits if limits is not None else _height_limits(view)
    h = np.ma.masked_where(view.void, view.heights)
    dx = float(view.x[1] - view.x[0]) if view.x.size > 1 else 1.0
    dy = float(view.y[1] - view.y[0]) if view.y.size > 1 else 1.0
    extent = (view.x[0] - dx / 2, view.x[-1] + dx / 2, view.y[0] - dy / 2, view.y[-1] + dy / 2)
    im = ax.imshow(h, origin="lower", extent=extent, cmap=_height_cmap(), vmin=lo, vmax=hi,
                   interpolation="nearest")
    if colorbar and zoom is None:
        plt.colorbar(im, ax=ax, fraction=0.035, pad=0.01, label="surface height [m]")
    fp = _footprint(view)
    ax.fill(fp[:, 0], fp[:, 1], facecolor=(0.2, 0.45, 0.9, 0.15), edgecolor="tab:blue", lw=1.0,
            ls="--", label=f"depth-camera view (to {view.far:g} m)")
    seen = view.pixel_points[view.depth_m < view.far - 1e-3]
    ax.scatter(seen[:, 0], seen[:, 1], s=0.2, color="tab:blue", alpha=0.35, lw=0, zorder=2)
    lo_s, hi_s = _scan_limits(view)
    sc = ax.scatter(view.scan_points[:, 0], view.scan_points[:, 1], c=view.scan,
                    s=6 if zoom is None else 24, cmap="cool", vmin=lo_s, vmax=hi_s,
                    edgecolors="k", linewidths=0.2, label="scan dots", zorder=3)
    if colorbar and zoom is not None:
        plt.colorbar(sc, ax=ax, fraction=0.046, pad=0.01,
                     label="scan value 5·clip(z_base − h_norm − h, ±1)")
    for s in view.segments:
        ax.plot(s[:, 0], s[:, 1], color="k", lw=1.4, solid_capstyle="round", zorder=4)
    ax.scatter(view.feet[:, 0], view.feet[:, 1], s=12, color="k", zorder=4)
    bx, by = view.base_pos[:2]
    L = 0.5 if zoom is None else 0.35
    yaw = view.yaw
    ax.annotate("", xy=(bx + L * np.cos(yaw), by + L * np.sin(yaw)), xytext=(bx, by),
                arrowprops=dict(arrowstyle="-|>", color="red", lw=1.8), zorder=5)
    ax.plot([bx], [by], marker="o", ms=5, color="red", mec="white", zorder=6,
            label="base at spawn, heading")
    if zoom is not None:
        ax.set_xlim(bx - zoom, bx + zoom)
        ax.set_ylim(by - zoom, by + zoom)
    else:
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m] (forward)")
    ax.set_ylabel("y [m] (left)")
    if legend:
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    return im


def _section_polygons(view: SpawnView, y0: float) -> list[np.ndarray]:
    """x-z outlines (4, 2) of the active boxes that the plane y = y0 cuts (boxes are pitched
    about y only, so a cut is the box's x-z rectangle)."""
    polys = []
    for c, hf, r, on in zip(view.box_center, view.box_half, view.box_rot, view.box_active):
        if not on or abs(y0 - c[1]) > hf[1]:
            continue
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], np.float32) * hf[[0, 2]]
        rxz = r[np.ix_([0, 2], [0, 2])]
        polys.append(c[[0, 2]] + corners @ rxz.T)
    return polys


def draw_side(ax: Axes, view: SpawnView, fan_rays: int = 9, legend: bool = True) -> None:
    """Side profile in the vertical plane through the base (y = base y): box sections, ground
    or void, robot stick figure, base, and a fan of ``fan_rays`` depth-camera rays (evenly
    spaced rows of the image's centre column)."""
    from matplotlib.patches import Polygon

    y0 = float(view.base_pos[1])
    x0, x1 = float(view.x[0]), float(view.x[-1])
    polys = _section_polygons(view, y0)
    tops = [p[:, 1].max() for p in polys] + [view.ground_z, float(view.base_pos[2])]
    z_hi = max(tops) + 0.4
    solid = view.heights[~view.void]
    z_lo = min(float(solid.min()) if solid.size else 0.0, 0.0) - 0.4
    if view.ground_z >= z_lo:
        ax.fill_between([x0, x1], z_lo, view.ground_z, color="0.55", lw=0, label="ground")
    else:  # corridor over a void: dark below the corridor surface, boxes drawn over it
        ax.fill_between([x0, x1], z_lo, 0.0, color=_VOID_RGB, lw=0,
                        label=f"void (ground plane at {view.ground_z:g} m)")
    for i, p in enumerate(polys):
        ax.add_patch(Polygon(p, closed=True, facecolor="tan", edgecolor="saddlebrown", lw=0.8,
                             label="terrain boxes (section)" if i == 0 else None))
    # Camera rays: evenly spaced rows of the centre column(s).
    h, w = view.depth_m.shape
    cols = [w // 2 - 1, w // 2] if w % 2 == 0 and w > 1 else [w // 2]
    rows = np.unique(np.linspace(0, h - 1, fan_rays).round().astype(int))
    cam = view.cam_pos
    for k, row in enumerate(rows):
        end = view.pixel_points[row, cols].mean(axis=0)
        hit = view.depth_m[row, cols].mean() < view.far - 1e-3
        ax.plot([cam[0], end[0]], [cam[2], end[2]], color="tab:orange", lw=0.8,
                ls="-" if hit else ":", zorder=3,
                label=("camera rays (dotted: no hit before far)" if k == 0 else None))
        if hit:
            ax.plot([end[0]], [end[2]], "o", color="tab:orange", ms=2.5, zorder=3)
    centre = view.pixel_points[:, cols].mean(axis=1)
    hits = view.depth_m[:, cols].mean(axis=1) < view.far - 1e-3
    ax.plot(centre[hits, 0], centre[hits, 2], ".", color="tab:orange", ms=1.5, zorder=3)
    for s in view.segments:
        ax.plot(s[:, 0], s[:, 2], color="k", lw=1.4, solid_capstyle="round", zorder=4)
    ax.plot([view.base_pos[0]], [view.base_pos[2]], "o", color="red", mec="white", ms=5,
            zorder=5, label="base")
    ax.plot([cam[0]], [cam[2]], "s", color="tab:orange", mec="k", ms=4, zorder=5,
            label=f"camera (pitch {np.degrees(view.camera_pitch):+.1f}°, + = down)")
    ax.set_xlim(x0, x1)
    ax.set_ylim(z_lo, z_hi)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    if legend:
        ax.legend(loc="best", fontsize=7, framealpha=0.8, ncol=2)


def draw_depth(ax: Axes, view: SpawnView, colorbar: bool = True) -> None:
    """The robot's depth image at spawn (metric; row 0 top, column 0 left)."""
    import matplotlib.pyplot as plt

    im = ax.imshow(view.depth_m, cmap="viridis_r", vmin=0.0, vmax=view.far,
                   interpolation="nearest")
    if colorbar:
        plt.colorbar(im, ax=ax, fraction=0.046, pad=0.02,
                     label=f"depth [m] (obs = d/{view.far:g} − 0.5)")
    h, w = view.depth_m.shape
    ax.set_xlabel(f"column (0 = left of image), {w} px")
    ax.set_ylabel(f"row (0 = top), {h} px")


def _suptitle(view: SpawnView) -> str:
    b, s = view.base_pos, view.spawn_surface
    return (f"{view.robot} on {view.title}: base at spawn ({b[0]:.2f}, {b[1]:.2f}, {b[2]:.2f}) m, "
            f"{b[2] - s[2]:.2f} m above the surface")


def draw_view(view: SpawnView, fan_rays: int = 9) -> Figure:
    """One figure: tile top view, zoomed top view with scan dots, side profile, depth image."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(16, 9.5), layout="constrained")
    gs = fig.add_gridspec(2, 2, width_ratios=[2.3, 1], height_ratios=[1.45, 1])
    ax_top = fig.add_subplot(gs[0, 0])
    draw_top(ax_top, view)
    ax_top.set_title("(a) top view of the tile" + (" (dark = void)" if view.void.any() else ""))
    ax_zoom = fig.add_subplot(gs[0, 1])
    draw_top(ax_zoom, view, zoom=1.1, colorbar=True, legend=False)
    ax_zoom.set_title("(a') around the robot: scan dots, coloured by value")
    ax_side = fig.add_subplot(gs[1, 0])
    draw_side(ax_side, view, fan_rays=fan_rays)
    ax_side.set_title(f"(b) side section at y = {view.base_pos[1]:.2f} m (through the base)")
    ax_depth = fig.add_subplot(gs[1, 1])
    draw_depth(ax_depth, view)
    ax_depth.set_title("(c) depth image at spawn")
    fig.suptitle(_suptitle(view), fontsize=12)
    return fig


def draw_montage(views: Sequence[SpawnView], ncols: int = 3, fan_rays: int = 7) -> Figure:
    """Grid of views: per view, a top view above a side profile."""
    import matplotlib.pyplot as plt

    if not views:
        raise ValueError("draw_montage needs at least one view")
    n = len(views)
    ncols = min(ncols, n)
    nrows = -(-n // ncols)
    fig = plt.figure(figsize=(6.0 * ncols, 5.6 * nrows), layout="constrained")
    outer = fig.add_gridspec(nrows, ncols + 1, width_ratios=[1.0] * ncols + [0.035])
    lims = [_height_limits(v) for v in views]
    limits = (min(lo for lo, _ in lims), max(hi for _, hi in lims))
    im = None
    for i, v in enumerate(views):
        cell = outer[i // ncols, i % ncols].subgridspec(2, 1, height_ratios=[2.0, 1])
        ax = fig.add_subplot(cell[0])
        im = draw_top(ax, v, colorbar=False, legend=(i == 0), limits=limits)
        ax.set_title(v.title, fontsize=11)
        ax.set_xlabel("")
        ax2 = fig.add_subplot(cell[1])
        draw_side(ax2, v, fan_rays=fan_rays, legend=False)
    cax = fig.add_subplot(outer[:, -1])
    fig.colorbar(im, cax=cax, label="surface height [m]")
    fig.suptitle(f"{views[0].robot} at spawn. Top: surface height (top of the highest box, "
                 f"overhead crawl bars included; dark = void), scan dots, depth-camera view "
                 f"(dashed). Bottom: section through the base with camera rays.", fontsize=11)
    return fig


def terrain_label(terrain_type: int, level: int) -> str:
    """'stairs_up level 5'."""
    return f"{TerrainType(terrain_type).name.lower()} level {level}"
