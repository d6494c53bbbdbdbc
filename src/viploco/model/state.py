"""Pytrees of the internal model: parameters, model state, step statistics, batch.

Kinodynamic state layout (``x``, size dx = 12 + 2 nj), as the env's ``com_state``:
base position (3) [m], roll-pitch-yaw (3) [rad], linear velocity (3) [m/s], angular
velocity (3, body frame) [rad/s], joint positions q (nj) [rad], joint velocities q̇ (nj)
[rad/s]. The env's ``com_state`` is in the world frame.

**Anchor convention (``viploco.model.frames``).** Inside the model, x is seen from the
*anchor*, the most recent posterior step: the base xy, the yaw (with
``InternalModelConfig.heading_frame``, the default) and the angles of joints without a
position range (``ModelDims.unbounded_joints``: wheels) are relative to the anchor, and the
base velocity and displacement are expressed in the anchor's heading frame (rotated by -yaw
about z). Hence a posterior x has these entries at 0 exactly, and a prior x after k imagined
steps carries the change accumulated since the anchor; z stays the world height. Training
targets follow the same rule (``viploco.model.frames.com_targets``), and the networks never
read the anchored entries.
"""

from __future__ import annotations

from typing import Any

import jax
from flax import struct

from viploco.model.config import InternalModelConfig, ModelDims


@struct.dataclass
class InternalModelParams:
    """Learned parameters plus the (static) config and data sizes they were built for."""

    variables: Any
    """The flax ``params`` collection of :class:`viploco.model.networks.InternalModel`."""
    cfg: InternalModelConfig = struct.field(pytree_node=False)
    """Config the networks were built with (static under jit)."""
    dims: ModelDims = struct.field(pytree_node=False)
    """Data sizes the networks were built for (static under jit)."""


@struct.dataclass
class ModelState:
    """Model state y = [x, h, z], batched over a leading axis ``B`` (or any leading axes)."""

    h: jax.Array
    """(B, deter) GRU state."""
    z: jax.Array
    """(B, stoch * classes) one-hot sample of the categorical latents (straight-through)."""
    x: jax.Array
    """(B, dx) kinodynamic state, xy relative to the anchor (module docstring)."""


@struct.dataclass
class ObserveStats:
    """Distributions computed in one observe step (unimix applied)."""

    post_logp: jax.Array
    """(B, stoch, classes) log-probabilities of the posterior p^z(z | e, h)."""
    prior_logp: jax.Array
    """(B, stoch, classes) log-probabilities of the prior d^z(z | h)."""


@struct.dataclass
class ModelBatch:
    """Time-major training sequences for the internal model, one entry per model step (10 Hz)."""

    proprio: jax.Array
    """(T, B, P) proprioception at the model step."""
    depth: jax.Array
    """(T, B, H, W) depth image in [-0.5, 0.5]."""
    action: jax.Array
    """(T, B, na) action applied during model step t (GRU input at t+1, reward head at t)."""
    reward: jax.Array
    """(T, B) sum of the 5 policy-step rewards of the interval [t, t+1)."""
    value_target: jax.Array
    """(T, B) value target at step t (e.g. PPO lambda-return)."""
    com_state: jax.Array
    """(T, B, dx) ground-truth kinodynamic state, world-frame base position."""
    expert_action: jax.Array
    """(T, B, na) expert action at step t (behaviour-cloning target of pi_phi)."""
    is_first: jax.Array
    """(T, B) bool, True at the first step of an episode (the model state is reset there)."""
