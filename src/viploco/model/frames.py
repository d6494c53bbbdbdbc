"""The anchor convention of the kinodynamic state x (``viploco.model.state``).

Some entries of x cannot be identified from the model's egocentric inputs: the base xy
(no observation sees where the robot stands), the yaw where the commanded heading is free
(flat tiles), and the angle of a joint without a position range (TronA1-W's wheels, ~130 rad
after a 20 s episode). The model carries them relative to the *anchor*, its most recent
posterior step: a posterior x has them at 0 exactly, a prior x k imagined steps later carries
the change since the anchor. With ``InternalModelConfig.heading_frame`` (default) the base
velocity and the displacement are also expressed in the anchor's heading frame (rotated by
-yaw about z), so that x is the same for the same motion in any direction.

The networks never read the anchored entries: they are 0 in every x that training feeds
them under the variational objective, so weights on them would stay at their random
initial values and only perturb imagination and planning, where the entries are not 0.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from viploco.model.config import COM_BASE_DIM, InternalModelConfig, ModelDims

Array = jax.Array

YAW_INDEX = 5
"""Index of the yaw [rad] in x."""


def anchored_mask(cfg: InternalModelConfig, dims: ModelDims) -> np.ndarray:
    """(dx,) bool: entries of x held relative to the anchor (base xy; the yaw with
    ``cfg.heading_frame``; the angles of ``dims.unbounded_joints``)."""
    return anchored_entries(dims.com, cfg.heading_frame, dims.unbounded_joints)


def anchored_entries(dx: int, heading_frame: bool, unbounded_joints: Sequence[int] = ()
                     ) -> np.ndarray:
    """:func:`anchored_mask` from the raw sizes: (dx,) bool."""
    mask = np.zeros(dx, bool)
    mask[0:2] = True
    if heading_frame:
        mask[YAW_INDEX] = True
    for j in unbounded_joints:
        mask[COM_BASE_DIM + int(j)] = True
    return mask


def without_anchored(x: Array, mask: np.ndarray) -> Array:
    """x with its anchored entries set to 0 (what the networks read)."""
    return jnp.where(mask, jnp.zeros((), x.dtype), x)


def wrap_angle(a: Array) -> Array:
    """Angle wrapped into [-pi, pi) [rad]."""
    return jnp.mod(a + jnp.pi, 2.0 * jnp.pi) - jnp.pi


def rotate_xy(v: Array, yaw: Array) -> Array:
    """``v`` (..., >= 2) with its first two components rotated by -yaw about z (world to
    heading frame); the other components unchanged. ``yaw`` (...)."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    vx, vy = v[..., 0], v[..., 1]
    xy = jnp.stack([c * vx + s * vy, -s * vx + c * vy], axis=-1)
    return jnp.concatenate([xy, v[..., 2:]], axis=-1)


def com_targets(com_state: Array, is_first: Array, heading_frame: bool = True,
                unbounded_joints: Sequence[int] = ()) -> tuple[Array, Array, Array]:
    """Targets of the CoM losses under the anchor convention.

    Args:
      com_state: (T, B, dx) ground truth, the env's layout (world-frame position, yaw and
        base velocity).
      is_first: (T, B) bool.
      heading_frame: express yaw, velocity and displacement relative to the anchor's heading
        (``InternalModelConfig.heading_frame``).
      unbounded_joints: joint indices whose angle is anchor-relative
        (``ModelDims.unbounded_joints``).
    Returns:
      post_target (T, B, dx): com_state[t] with the anchored entries 0 (heading frame:
        velocity rotated by -yaw_t).
      prior_target (T, B, dx): com_state[t] seen from the anchor at t-1: base xy =
        p_t - p_{t-1}, unbounded joint angles q_t - q_{t-1}; heading frame: yaw =
        wrap(yaw_t - yaw_{t-1}), displacement and velocity rotated by -yaw_{t-1}.
      prior_mask (T, B) bool: False where the prior has no valid previous state
        (t = 0 or is_first[t]).
    """
    prev = jnp.concatenate([com_state[:1], com_state[:-1]], axis=0)
    mask = anchored_entries(com_state.shape[-1], heading_frame, unbounded_joints)
    joints = np.flatnonzero(mask[COM_BASE_DIM:]) + COM_BASE_DIM
    step = com_state[..., 0:2] - prev[..., 0:2]
    post_target = com_state
    prior_target = com_state.at[..., 0:2].set(step)
    if heading_frame:
        yaw, yaw_prev = com_state[..., YAW_INDEX], prev[..., YAW_INDEX]
        post_target = post_target.at[..., 6:9].set(rotate_xy(com_state[..., 6:9], yaw))
        prior_target = prior_target.at[..., 0:2].set(rotate_xy(step, yaw_prev))
        prior_target = prior_target.at[..., YAW_INDEX].set(wrap_angle(yaw - yaw_prev))
        prior_target = prior_target.at[..., 6:9].set(rotate_xy(com_state[..., 6:9], yaw_prev))
    if joints.size:
        prior_target = prior_target.at[..., joints].set(
            com_state[..., joints] - prev[..., joints])
    post_target = without_anchored(post_target, mask)
    prior_mask = ~is_first.astype(bool)
    prior_mask = prior_mask.at[0].set(False)
    return post_target, prior_target, prior_mask
