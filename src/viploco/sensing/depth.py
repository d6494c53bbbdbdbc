"""Pure-JAX depth camera: analytic ray casting against a tile's boxes and ground plane.

The camera sees exactly the geometry the physics sees (:class:`~viploco.terrain.tiles.Terrain`
boxes plus the ground half-space ``z <= ground_z``). Each ray is tested against every box
with a slab test in the box frame (oriented boxes, pitched ramps included) and against the
ground plane; the nearest hit wins. Depth is the distance along the optical axis (not along
the ray), clipped to ``[0, far]``; rays that hit nothing read ``far``. A camera inside a box or
below the ground reads 0.

All functions act on one env; vmap over envs. See :mod:`viploco.sensing.benchmark` for speed.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from viploco.terrain.tiles import Terrain

_EPS = 1e-12


@dataclasses.dataclass(frozen=True)
class DepthConfig:
    """Depth image settings (fact sheet A "Depth camera": 64x64, 58 deg horizontal FOV).

    The noise model is off by default (the public code renders noise-free depth).
    """

    height: int = 64
    """Image rows H."""
    width: int = 64
    """Image columns W."""
    hfov_deg: float = 58.0
    """Horizontal field of view [deg]; pixels are square, so vfov follows from H / W."""
    far: float = 2.0
    """Far clip [m] (Go1 2, Cassie and TRON1 4)."""
    cull_boxes: int = 0
    """If > 0, test only this many boxes per camera, the nearest to it (exact only when at
    most that many boxes lie within ``far``); 0 tests every box."""
    noise_std: float = 0.0
    """Gaussian depth noise std at 0 m [m]."""
    noise_std_per_m2: float = 0.0
    """Extra noise std per squared metre of depth [1/m] (stereo error grows with d^2)."""
    dropout_prob: float = 0.0
    """Per-pixel probability of an invalid pixel."""
    dropout_value: float = 0.0
    """Depth [m] written to invalid pixels (real depth cameras report 0)."""
    frame_drop_prob: float = 0.0
    """Per-image probability that the previous image is returned instead (a dropped frame)."""

    def __post_init__(self) -> None:
        if self.height < 1 or self.width < 1:
            raise ValueError("DepthConfig: height and width must be >= 1")
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError("DepthConfig: hfov_deg must be in (0, 180)")
        if self.far <= 0:
            raise ValueError("DepthConfig: far must be > 0")
        for name in ("dropout_prob", "frame_drop_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"DepthConfig: {name} must be in [0, 1]")

    @property
    def focal(self) -> float:
        """Focal length in pixels."""
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)


def _pixel_slopes(cfg: DepthConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per column the y slope (left positive), per row the z slope (up positive)."""
    f = cfg.focal
    right = (np.arange(cfg.width) + 0.5 - cfg.width / 2) / f
    down = (np.arange(cfg.height) + 0.5 - cfg.height / 2) / f
    return (-right).astype(np.float32), (-down).astype(np.float32)


def ray_directions(cfg: DepthConfig) -> jax.Array:
    """(H, W, 3) ray directions in the camera frame, unnormalised with x = 1.

    Row 0 is the top of the image, column 0 its left, so the ray parameter of a hit is its
    depth along the optical axis.
    """
    sy, sz = _pixel_slopes(cfg)
    h, w = cfg.height, cfg.width
    dirs = np.stack([np.ones((h, w), np.float32), np.broadcast_to(sy[None, :], (h, w)),
                     np.broadcast_to(sz[:, None], (h, w))], axis=-1)
    return jnp.asarray(dirs)


def _safe_inv(d: jax.Array) -> jax.Array:
    return 1.0 / jnp.where(jnp.abs(d) < _EPS, _EPS, d)


def _select_boxes(terrain: Terrain, cam_pos: jax.Array,
                  k: int) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """(center, half, rot, active) of the ``k`` boxes nearest the camera (all if k <= 0)."""
    center, half, rot, active = (terrain.box_center, terrain.box_half, terrain.box_rot,
                                 terrain.box_active)
    if k <= 0 or k >= center.shape[0]:
        return center, half, rot, active
    local = jnp.einsum("kji,kj->ki", rot, cam_pos[None] - center)
    dist = jnp.linalg.norm(jnp.maximum(jnp.abs(local) - half, 0.0), axis=-1)
    _, idx = jax.lax.top_k(-jnp.where(active, dist, jnp.inf), k)
    return center[idx], half[idx], rot[idx], active[idx]


def render_depth(terrain: Terrain, cam_pos: jax.Array, cam_rot: jax.Array,
                 cfg: DepthConfig) -> jax.Array:
    """(H, W) metric depth along the optical axis [m], in ``[0, far]``.

    Args:
      terrain: one env's tile.
      cam_pos: (3,) camera position in the world [m].
      cam_rot: (3, 3) rotation camera -> world (see :func:`viploco.sensing.camera.camera_pose`).

    The loop over boxes is unrolled at trace time into one elementwise chain with a running
    minimum, so that no (H, W, NB) intermediate is needed (XLA fuses it into one kernel).
    """
    sy_np, sz_np = _pixel_slopes(cfg)
    sy = jnp.asarray(sy_np)[None, :]  # (1, W)
    sz = jnp.asarray(sz_np)[:, None]  # (H, 1)
    center, half, rot, active = _select_boxes(terrain, cam_pos, cfg.cull_boxes)

    # Camera -> box frame: a ray (1, sy, sz) in the camera has direction M (1, sy, sz) and
    # origin o in the box frame; slab i is crossed at t = (+-half_i - o_i) / d_i.
    m = jnp.einsum("kji,jl->kil", rot, cam_rot)  # (K, 3, 3) = R_box^T R_cam
    o = jnp.einsum("kji,kj->ki", rot, cam_pos[None] - center)  # (K, 3)
    lo, hi = -half - o, half - o  # (K, 3)
    far = jnp.asarray(cfg.far, jnp.float32)
    best = jnp.full((cfg.height, cfg.width), far)
    for k in range(center.shape[0]):
        t_in, t_out = None, None
        for i in range(3):
            inv = _safe_inv(m[k, i, 0] + m[k, i, 1] * sy + m[k, i, 2] * sz)  # (H, W)
            t1, t2 = lo[k, i] * inv, hi[k, i] * inv
            near, farther = jnp.minimum(t1, t2), jnp.maximum(t1, t2)
            t_in = near if t_in is None else jnp.maximum(t_in, near)
            t_out = farther if t_out is None else jnp.minimum(t_out, farther)
        hit = (t_in <= t_out) & (t_out > 0.0) & active[k]
        best = jnp.minimum(best, jnp.where(hit, jnp.maximum(t_in, 0.0), far))

    # Ground half-space z <= ground_z.
    dz = cam_rot[2, 0] + cam_rot[2, 1] * sy + cam_rot[2, 2] * sz  # (H, W)
    height = cam_pos[2] - terrain.ground_z
    t_ground = jnp.where(dz < 0.0, height / jnp.maximum(-dz, _EPS), far)
    t_ground = jnp.where(height > 0.0, t_ground, 0.0)
    return jnp.clip(jnp.minimum(best, t_ground), 0.0, far)


def normalize_depth(depth: jax.Array, far: float) -> jax.Array:
    """Depth in [0, far] [m] -> [-0.5, 0.5] (public code: d / far - 0.5)."""
    return jnp.clip(depth, 0.0, far) / far - 0.5


def apply_noise(depth: jax.Array, key: jax.Array, cfg: DepthConfig,
                previous: jax.Array | None = None) -> jax.Array:
    """Corrupt depth images ``(..., H, W)`` [m] with the config's noise model.

    Distance-dependent Gaussian noise ``std = noise_std + noise_std_per_m2 * d^2``, per-pixel
    dropout to ``dropout_value``, then clipping to [0, far]; with ``previous`` given (same
    shape), each image is replaced by it with probability ``frame_drop_prob``. A config with
    all noise off returns ``depth`` unchanged.
    """
    k_noise, k_drop, k_frame = jax.random.split(key, 3)
    out = depth
    if cfg.noise_std > 0.0 or cfg.noise_std_per_m2 > 0.0:
        std = cfg.noise_std + cfg.noise_std_per_m2 * jnp.square(depth)
        out = out + std * jax.random.normal(k_noise, depth.shape, depth.dtype)
    if cfg.dropout_prob > 0.0:
        out = jnp.where(jax.random.bernoulli(k_drop, cfg.dropout_prob, depth.shape),
                        cfg.dropout_value, out)
    out = jnp.clip(out, 0.0, cfg.far)
    if previous is not None and cfg.frame_drop_prob > 0.0:
        out = drop_frames(out, k_frame, cfg.frame_drop_prob, previous)
    return out


def drop_frames(images: jax.Array, key: jax.Array, prob: float,
                previous: jax.Array) -> jax.Array:
    """Each image ``(..., H, W)`` replaced by ``previous`` (same shape, any units) with
    probability ``prob``: a dropped frame hands the held image again."""
    dropped = jax.random.bernoulli(key, prob, images.shape[:-2])
    return jnp.where(dropped[..., None, None], previous, images)
