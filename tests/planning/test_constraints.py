"""Constraint set of the planner: hand-derived hinge sums, base-frame twist, limits builder."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from viploco.planning.constraints import (
    VIOLATION_TERMS,
    ConstraintConfig,
    StateLayout,
    constraint_violation,
    make_limits,
    rpy_to_matrix,
    violation_terms,
)

NJ = 2


def _limits(**kw):
    q_range = np.array([[-1.0, 1.0], [0.0, 0.0]])  # joint 1 "unlimited" (MuJoCo: lo >= hi)
    cfg = ConstraintConfig(lin_vel_max=(2.0, 1.0, 1.5), ang_vel_max=(1.0, 1.0, 1.0), **kw)
    return make_limits(q_range, np.array([10.0, 30.0]), -0.5, 0.5, num_actions=3, config=cfg)


def _x(q=(0.0, 0.0), qd=(0.0, 0.0), rpy=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0)):
    return jnp.array([0.0, 0.0, 0.3, *rpy, *v, *w, *q, *qd], jnp.float32)


def test_standard_layout():
    lay = StateLayout.standard(12)
    assert (lay.rpy, lay.lin_vel, lay.ang_vel, lay.q, lay.qd) == (
        (3, 6), (6, 9), (9, 12), (12, 24), (24, 36))
    assert lay.num_joints == 12


def test_make_limits_unlimited_rows_and_config():
    lim = _limits(joint_range_margin=0.1, joint_velocity_fraction=0.5)
    np.testing.assert_allclose(lim.q_low, [-0.9, -np.inf])
    np.testing.assert_allclose(lim.q_high, [0.9, np.inf])
    np.testing.assert_allclose(lim.qd_max, [5.0, 15.0])
    np.testing.assert_allclose(lim.action_low, [-0.5] * 3)
    assert lim.layout == StateLayout.standard(NJ)


def test_make_limits_errors():
    with pytest.raises(ValueError, match="q_range"):
        make_limits(np.zeros(3), np.zeros(3), -1, 1, 3)
    with pytest.raises(ValueError, match="velocity_limit"):
        make_limits(np.zeros((3, 2)), np.zeros(2), -1, 1, 3)
    with pytest.raises(ValueError, match="empties"):
        make_limits(np.array([[-0.1, 0.1]]), np.ones(1), -1, 1, 1,
                    ConstraintConfig(joint_range_margin=0.2))


def test_feasible_is_exactly_zero():
    lim = _limits()
    x = _x(q=(0.9, 123.0), qd=(-9.0, 29.0), v=(1.9, -0.9, 1.4), w=(0.5, -0.5, 0.9))
    assert float(constraint_violation(x, jnp.array([0.5, -0.5, 0.0]), lim)) == 0.0


def test_hand_derived_violation_sum():
    lim = _limits()
    # q0 0.1 above its range, |qd1| 0.2 above 30, |w_z| 0.3 above 1, action 0.05 below -0.5.
    x = _x(q=(1.1, -50.0), qd=(0.0, -30.2), w=(0.0, 0.0, -1.3))
    v = constraint_violation(x, jnp.array([0.0, -0.55, 0.0]), lim)
    assert float(v) == pytest.approx(0.1 + 0.2 + 0.3 + 0.05, abs=1e-5)


def test_lin_vel_bounded_in_base_frame():
    lim = _limits()
    # Yawed by 90 deg, moving along world +y at 1.5 m/s = base-frame forward 1.5 m/s: feasible
    # against (2, 1, 1.5) in the base frame, although world |v_y| > 1.
    x = _x(rpy=(0.0, 0.0, math.pi / 2), v=(0.0, 1.5, 0.0))
    assert float(constraint_violation(x, jnp.zeros(3), lim)) == pytest.approx(0.0, abs=1e-6)
    world = StateLayout(rpy=(3, 6), lin_vel=(6, 9), ang_vel=(9, 12), q=(12, 14), qd=(14, 16),
                        lin_vel_in_world=False)
    assert float(constraint_violation(x, jnp.zeros(3), lim, world)) == pytest.approx(0.5)


def test_rpy_matrix_is_zyx():
    r, p, y = 0.3, -0.2, 1.1
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    np.testing.assert_allclose(rpy_to_matrix(jnp.array([r, p, y])), rz @ ry @ rx, atol=1e-6)


def test_wrong_x_size_is_explained():
    with pytest.raises(ValueError, match="StateLayout"):
        constraint_violation(jnp.zeros(10), jnp.zeros(3), _limits())


def test_violation_terms_by_hand_and_their_sum():
    lim = _limits()
    # joint 0 at 1.25 (0.25 over), joint 0 speed 12 (2 over), v_y 1.5 (0.5 over),
    # w_z -1.25 (0.25 over), actions (0.75, -0.5, -1.0): 0.25 + 0.5 outside
    x = _x(q=(1.25, 7.0), qd=(12.0, 0.0), v=(0.0, 1.5, 0.0), w=(0.0, 0.0, -1.25))
    a = jnp.array([0.75, -0.5, -1.0])
    terms = violation_terms(x, a, lim)
    assert tuple(terms) == VIOLATION_TERMS
    want = {"joint_pos": 0.25, "joint_vel": 2.0, "lin_vel": 0.5, "ang_vel": 0.25,
            "action": 0.75}
    for name, value in want.items():
        assert float(terms[name]) == pytest.approx(value, abs=1e-6), name
    assert float(constraint_violation(x, a, lim)) == pytest.approx(3.75, abs=1e-5)
