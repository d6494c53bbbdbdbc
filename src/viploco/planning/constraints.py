"""Constraint set C of the planner (paper Eq. 3): joint limits, base twist bounds, actions.

The planner reads constraints on the *predicted kinodynamic state* x (the CoM state the
internal model predicts at every imagined step) and on the action. ``constraint_violation``
is a sum of hinge terms: it is 0 exactly when every bound holds and grows linearly with the
distance outside the bounds, so it doubles as a "how infeasible" measure for ranking
infeasible samples.

Bounds (all symmetric except joint positions and actions):

* joint position ``q_low <= q <= q_high``            [rad]   (nj,)
* joint velocity ``|q̇| <= qd_max``                   [rad/s] (nj,)
* base linear velocity ``|v_i| <= lin_vel_max_i``    [m/s]   (3,)  in the base frame
* base angular velocity ``|ω_i| <= ang_vel_max_i``   [rad/s] (3,)  in the base frame
* action ``action_low <= a <= action_high``          [-]     (na,)

Unbounded entries use ``±inf`` (e.g. wheel joints have no position range); a hinge against
an infinite bound is exactly 0.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@dataclasses.dataclass(frozen=True)
class StateLayout:
    """Where the pieces of the kinodynamic state x sit (static, hashable).

    Each field is a ``(start, stop)`` slice into x. Use :meth:`standard` for the project
    layout ``x = [pos 3, rpy 3, lin vel 3, ang vel 3 (body), q nj, q̇ nj]``, position, yaw
    and velocity in the frame of the model's anchor (``viploco.model.frames``): rotating the
    velocity by rpy still gives the base frame.
    """

    rpy: tuple[int, int]
    """Roll, pitch, yaw [rad] (ZYX convention: R = Rz(yaw) Ry(pitch) Rx(roll))."""
    lin_vel: tuple[int, int]
    """Base linear velocity [m/s]."""
    ang_vel: tuple[int, int]
    """Base angular velocity [rad/s], base frame."""
    q: tuple[int, int]
    """Joint positions [rad]."""
    qd: tuple[int, int]
    """Joint velocities [rad/s]."""
    lin_vel_in_world: bool = True
    """True: ``lin_vel`` is in the world (or anchor) frame and is rotated into the base
    frame (with ``rpy``) before it is bounded. False: it already is in the base frame."""

    @classmethod
    def standard(cls, num_joints: int) -> StateLayout:
        """The project layout (docs/ARCHITECTURE.md, ``com_state``), dx = 12 + 2·nj."""
        if num_joints < 0:
            raise ValueError(f"num_joints must be >= 0, got {num_joints}.")
        nj = num_joints
        return cls(rpy=(3, 6), lin_vel=(6, 9), ang_vel=(9, 12), q=(12, 12 + nj),
                   qd=(12 + nj, 12 + 2 * nj))

    @property
    def num_joints(self) -> int:
        return self.q[1] - self.q[0]


@struct.dataclass
class ConstraintLimits:
    """Bounds of the constraint set (a pytree of arrays; shared by all robots of one kind)."""

    q_low: jax.Array
    """(nj,) lower joint position bound [rad]; -inf for unbounded joints."""
    q_high: jax.Array
    """(nj,) upper joint position bound [rad]; +inf for unbounded joints."""
    qd_max: jax.Array
    """(nj,) joint speed bound |q̇| [rad/s]."""
    lin_vel_max: jax.Array
    """(3,) base-frame linear velocity bound |v| [m/s]."""
    ang_vel_max: jax.Array
    """(3,) base-frame angular velocity bound |ω| [rad/s]."""
    action_low: jax.Array
    """(na,) lower action bound (also the sampling clip of the planner)."""
    action_high: jax.Array
    """(na,) upper action bound."""
    layout: StateLayout = struct.field(pytree_node=False)
    """Where q, q̇ and the base twist sit in x (static)."""


@dataclasses.dataclass(frozen=True)
class ConstraintConfig:
    """Base twist bounds of the constraint set (config; robot-independent numbers).

    The paper names the bound type (base twist on linear and angular velocity) but gives no
    numbers; these defaults are generous envelopes around the commanded ranges.
    """

    lin_vel_max: tuple[float, float, float] = (2.0, 1.0, 1.5)
    """|v_x|, |v_y|, |v_z| bound in the base frame [m/s]."""
    ang_vel_max: tuple[float, float, float] = (3.0, 3.0, 3.0)
    """|ω_x|, |ω_y|, |ω_z| bound in the base frame [rad/s]."""
    joint_range_margin: float = 0.0
    """Joint position range shrunk by this on both sides [rad] (negative widens it)."""
    joint_velocity_fraction: float = 1.0
    """Joint speed bound = this · the robot's velocity limit."""


def make_limits(
    q_range: np.ndarray | jax.Array,
    velocity_limit: np.ndarray | jax.Array,
    action_low: np.ndarray | jax.Array | float,
    action_high: np.ndarray | jax.Array | float,
    num_actions: int,
    config: ConstraintConfig = ConstraintConfig(),
    layout: StateLayout | None = None,
) -> ConstraintLimits:
    """Build :class:`ConstraintLimits` from robot arrays and twist config.

    Args:
      q_range: (nj, 2) joint position range [rad] in policy joint order (MuJoCo
        ``jnt_range``); rows with ``low >= high`` (MuJoCo's "unlimited", e.g. wheels) or
        non-finite entries become ``(-inf, inf)``.
      velocity_limit: (nj,) joint velocity limit [rad/s] (``RobotSpec.velocity_limit``).
      action_low, action_high: scalar or (na,) action bounds (e.g. ``∓RobotSpec.action_clip``).
      num_actions: na.
      config: base twist bounds and joint-bound scaling.
      layout: layout of x; default ``StateLayout.standard(nj)``.
    """
    q_range = np.asarray(q_range, dtype=np.float64)
    vel = np.asarray(velocity_limit, dtype=np.float64)
    if q_range.ndim != 2 or q_range.shape[1] != 2:
        raise ValueError(f"q_range must have shape (nj, 2), got {q_range.shape}.")
    if vel.shape != (q_range.shape[0],):
        raise ValueError(
            f"velocity_limit must have shape ({q_range.shape[0]},) to match q_range, got "
            f"{vel.shape}.")
    lo, hi = q_range[:, 0].copy(), q_range[:, 1].copy()
    unlimited = ~(np.isfinite(lo) & np.isfinite(hi)) | (lo >= hi)
    lo = np.where(unlimited, -np.inf, lo + config.joint_range_margin)
    hi = np.where(unlimited, np.inf, hi - config.joint_range_margin)
    if np.any(lo > hi):
        raise ValueError(
            f"joint_range_margin {config.joint_range_margin} empties a joint range; use a "
            "smaller margin.")
    a_lo = np.broadcast_to(np.asarray(action_low, dtype=np.float64), (num_actions,))
    a_hi = np.broadcast_to(np.asarray(action_high, dtype=np.float64), (num_actions,))
    if np.any(a_lo > a_hi):
        raise ValueError("action_low must be <= action_high elementwise.")
    f32 = lambda v: jnp.asarray(v, dtype=jnp.float32)
    return ConstraintLimits(
        q_low=f32(lo), q_high=f32(hi), qd_max=f32(config.joint_velocity_fraction * vel),
        lin_vel_max=f32(config.lin_vel_max), ang_vel_max=f32(config.ang_vel_max),
        action_low=f32(a_lo), action_high=f32(a_hi),
        layout=StateLayout.standard(q_range.shape[0]) if layout is None else layout)


def rpy_to_matrix(rpy: jax.Array) -> jax.Array:
    """(3,) roll-pitch-yaw [rad] -> (3, 3) rotation base->world, R = Rz(y) Ry(p) Rx(r)."""
    r, p, y = rpy[0], rpy[1], rpy[2]
    cr, sr, cp, sp, cy, sy = jnp.cos(r), jnp.sin(r), jnp.cos(p), jnp.sin(p), jnp.cos(y), jnp.sin(y)
    return jnp.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _hinge(v: jax.Array) -> jax.Array:
    return jnp.sum(jnp.maximum(v, 0.0))


VIOLATION_TERMS: tuple[str, ...] = ("joint_pos", "joint_vel", "lin_vel", "ang_vel", "action")
"""Names of :func:`violation_terms`' entries, in the order they are summed."""


def violation_terms(
    x: jax.Array, action: jax.Array, limits: ConstraintLimits,
    layout: StateLayout | None = None,
) -> dict[str, jax.Array]:
    """The hinge violations of one (x, action) pair per kind of bound
    (:data:`VIOLATION_TERMS`), each () >= 0; :func:`constraint_violation` is their sum.

    Args:
      x: (dx,) kinodynamic state laid out as ``layout`` says.
      action: (na,) action.
      limits: bounds.
      layout: where q, q̇, twist sit in x; default ``limits.layout``.
    """
    layout = limits.layout if layout is None else layout
    sl = lambda s: x[s[0]:s[1]]
    if x.ndim != 1 or x.shape[0] < layout.qd[1]:
        raise ValueError(
            f"x has shape {x.shape} but the layout needs a 1-D x of >= {layout.qd[1]} entries "
            f"(12 + 2·nj with nj = {layout.num_joints}); pass the matching StateLayout.")
    q, qd = sl(layout.q), sl(layout.qd)
    v = sl(layout.lin_vel)
    if layout.lin_vel_in_world:
        v = rpy_to_matrix(sl(layout.rpy)).T @ v
    w = sl(layout.ang_vel)
    return {
        "joint_pos": _hinge(limits.q_low - q) + _hinge(q - limits.q_high),
        "joint_vel": _hinge(jnp.abs(qd) - limits.qd_max),
        "lin_vel": _hinge(jnp.abs(v) - limits.lin_vel_max),
        "ang_vel": _hinge(jnp.abs(w) - limits.ang_vel_max),
        "action": _hinge(limits.action_low - action) + _hinge(action - limits.action_high),
    }


def constraint_violation(
    x: jax.Array, action: jax.Array, limits: ConstraintLimits,
    layout: StateLayout | None = None,
) -> jax.Array:
    """Sum of hinge violations of one (x, action) pair; () >= 0, 0 iff feasible
    (the sum of :func:`violation_terms`; arguments as there)."""
    terms = violation_terms(x, action, limits, layout)
    return sum(terms[name] for name in VIOLATION_TERMS)
