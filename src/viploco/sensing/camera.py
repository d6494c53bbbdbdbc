"""Depth-camera pose from the base pose and the mount (fact sheet A, "Camera")."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def quat_to_rot(quat: jax.Array) -> jax.Array:
    """Unit quaternion (..., 4) (w, x, y, z) -> rotation matrix (..., 3, 3); normalises first."""
    q = quat / jnp.linalg.norm(quat, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def pitch_down_rot(pitch: jax.Array) -> jax.Array:
    """Rotation about +y by ``pitch`` [rad] (..., 3, 3): positive pitch turns +x downwards."""
    c, s = jnp.cos(pitch), jnp.sin(pitch)
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    return jnp.stack([jnp.stack([c, z, s], -1), jnp.stack([z, o, z], -1),
                      jnp.stack([-s, z, c], -1)], -2)


def camera_pose(base_pos: jax.Array, base_quat: jax.Array, mount_pos: jax.Array,
                pitch: jax.Array | float) -> tuple[jax.Array, jax.Array]:
    """Camera position (3,) [m] and rotation camera -> world (3, 3).

    Args:
      base_pos: (3,) base position in the world [m].
      base_quat: (4,) base orientation (w, x, y, z).
      mount_pos: (3,) camera position in the base frame [m]; it is rotated with the base (the
        public code adds it in the world frame, which is wrong whenever the base turns).
      pitch: () downward pitch of the camera about the base's y axis [rad], positive looks
        down (nominal mount pitch plus its per-episode noise).

    The camera frame is x forward (optical axis), y left, z up (docs/ARCHITECTURE.md).
    """
    base_rot = quat_to_rot(base_quat)
    cam_pos = base_pos + base_rot @ mount_pos
    cam_rot = base_rot @ pitch_down_rot(jnp.asarray(pitch, base_rot.dtype))
    return cam_pos, cam_rot
