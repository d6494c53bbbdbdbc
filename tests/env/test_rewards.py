"""Reward terms against hand-computed values on constructed contexts (no physics)."""

import jax.numpy as jnp
import numpy as np
import pytest

from viploco.env import rewards as R
from viploco.env.config import RewardConfig

CFG = RewardConfig()


def ctx(**kw):
    nj, nf = 3, 2
    base = dict(
        command=jnp.array([0.5, 0.0, 0.0]), lin_vel=jnp.array([0.5, 0.0, 0.0]),
        ang_vel=jnp.zeros(3), heading=jnp.zeros(()), torques=jnp.zeros(nj), qvel=jnp.zeros(nj),
        last_qvel=jnp.zeros(nj), q_offset=jnp.zeros(nj), action=jnp.zeros(nj),
        last_action=jnp.zeros(nj), leg_mask=jnp.ones(nj), wheel_mask=jnp.zeros(nj),
        feet_air_time=jnp.zeros(nf), first_contact=jnp.zeros(nf, bool),
        foot_force=jnp.zeros((nf, 3)), penalty_contact=jnp.zeros(4, bool),
        feet_on_edge=jnp.zeros(nf, bool), constraint_active=jnp.ones((), bool),
        cheat_active=jnp.ones((), bool), terminated=jnp.zeros((), bool), dt=0.02)
    base.update(kw)
    return R.RewardContext(**base)


def test_tracking_is_one_at_perfect_tracking():
    assert float(R.tracking_lin(ctx(), CFG)) == pytest.approx(1.0)
    assert float(R.tracking_ang(ctx(), CFG)) == pytest.approx(1.0)


def test_tracking_clipped_when_faster_than_commanded():
    # cmd 0.5, v 0.9 -> v clipped to 0.6 -> exp(-(0.1^2)/0.15)
    c = ctx(lin_vel=jnp.array([0.9, 0.0, 0.0]))
    assert float(R.tracking_lin(c, CFG)) == pytest.approx(np.exp(-0.01 / 0.15), rel=1e-5)
    # slower than commanded is not clipped: v 0.2 -> exp(-0.09/0.15)
    c = ctx(lin_vel=jnp.array([0.2, 0.0, 0.0]))
    assert float(R.tracking_lin(c, CFG)) == pytest.approx(np.exp(-0.09 / 0.15), rel=1e-5)
    # negative command: faster backwards is clipped at cmd - 0.1
    c = ctx(command=jnp.array([-0.5, 0.0, 0.0]), lin_vel=jnp.array([-1.0, 0.0, 0.0]))
    assert float(R.tracking_lin(c, CFG)) == pytest.approx(np.exp(-0.01 / 0.15), rel=1e-5)
    # zero command (vy always; vx in ~25 % of commands): clipped to [-0.1, 0.1] on both
    # sides, so drifting left and right cost the same
    left = ctx(lin_vel=jnp.array([0.5, 0.5, 0.0]))
    right = ctx(lin_vel=jnp.array([0.5, -0.5, 0.0]))
    assert float(R.tracking_lin(left, CFG)) == pytest.approx(np.exp(-0.01 / 0.15), rel=1e-5)
    assert float(R.tracking_lin(right, CFG)) == pytest.approx(float(R.tracking_lin(left, CFG)))
    back = ctx(command=jnp.zeros(3), lin_vel=jnp.array([-0.5, 0.0, 0.0]))
    assert float(R.tracking_lin(back, CFG)) == pytest.approx(np.exp(-0.01 / 0.15), rel=1e-5)


def test_penalties_hand_computed():
    c = ctx(torques=jnp.array([1.0, 2.0, 3.0]), qvel=jnp.array([0.1, 0.0, 0.0]),
            last_qvel=jnp.array([0.0, 0.0, 0.0]), action=jnp.array([1.0, 0.0, 0.0]),
            q_offset=jnp.array([0.0, 0.5, 0.0]), lin_vel=jnp.array([0.5, 0.0, 0.3]))
    assert float(R.torques(c, CFG)) == pytest.approx(14.0)
    assert float(R.dof_acc(c, CFG)) == pytest.approx((0.1 / 0.02) ** 2)
    assert float(R.action_rate(c, CFG)) == pytest.approx(1.0)
    assert float(R.dof_error(c, CFG)) == pytest.approx(0.25)
    assert float(R.lin_vel_z(c, CFG)) == pytest.approx(0.09)


def test_wheels_excluded_from_the_leg_only_penalties():
    # fact sheet: TRON1's action_rate and dof_error on leg joints only; torques and dof_acc
    # over every joint (the reference sums them over all 8)
    c = ctx(torques=jnp.array([1.0, 1.0, 5.0]), leg_mask=jnp.array([1.0, 1.0, 0.0]),
            wheel_mask=jnp.array([0.0, 0.0, 1.0]), qvel=jnp.array([0.0, 0.0, -4.0]),
            action=jnp.array([0.5, 0.0, 3.0]), q_offset=jnp.array([0.0, 0.5, 2.0]))
    assert float(R.torques(c, CFG)) == pytest.approx(27.0)
    assert float(R.dof_acc(c, CFG)) == pytest.approx((4.0 / 0.02) ** 2)
    assert float(R.action_rate(c, CFG)) == pytest.approx(0.25)
    assert float(R.dof_error(c, CFG)) == pytest.approx(0.25)
    assert float(R.wheel_vel(c, CFG)) == pytest.approx(4.0)


def test_feet_air_time():
    c = ctx(feet_air_time=jnp.array([0.7, 0.3]), first_contact=jnp.array([True, True]))
    assert float(R.feet_air_time(c, CFG)) == pytest.approx(0.2 - 0.2)
    c = ctx(feet_air_time=jnp.array([0.9, 0.3]), first_contact=jnp.array([True, False]))
    assert float(R.feet_air_time(c, CFG)) == pytest.approx(0.4)
    c = ctx(command=jnp.array([0.05, 0.0, 0.0]), feet_air_time=jnp.array([0.9, 0.3]),
            first_contact=jnp.array([True, False]))
    assert float(R.feet_air_time(c, CFG)) == 0.0


def test_constraint_terms():
    f = jnp.array([[5.0, 0.0, 1.0], [0.0, 0.0, 10.0]])  # foot 0 stumbles (5 > 4*1)
    assert float(R.feet_stumble(ctx(foot_force=f), CFG)) == 1.0
    assert float(R.feet_stumble(ctx(foot_force=f, constraint_active=jnp.zeros((), bool)), CFG)) == 0.0
    touching = jnp.array([False, True, False, True])
    assert float(R.collision(ctx(penalty_contact=touching), CFG)) == 2.0
    assert float(R.feet_edge(ctx(feet_on_edge=jnp.array([True, True])), CFG)) == 2.0
    assert float(R.cheat(ctx(heading=jnp.array(1.2)), CFG)) == 1.0
    assert float(R.cheat(ctx(heading=jnp.array(0.8)), CFG)) == 0.0
    assert float(R.stuck(ctx(lin_vel=jnp.array([0.05, 0.0, 0.0])), CFG)) == 1.0
    assert float(R.stuck(ctx(lin_vel=jnp.array([0.3, 0.0, 0.0])), CFG)) == 0.0


def test_compute_reward_scales_dt_and_clip():
    c = ctx(lin_vel=jnp.array([0.5, 0.0, 0.0]), terminated=jnp.ones((), bool))
    scales = {"tracking_lin": 1.5, "stuck": -1.0, "termination": -200.0}
    total, terms = R.compute_reward(c, scales, CFG, only_positive=False)
    assert float(terms["reward/tracking_lin"]) == pytest.approx(1.5 * 0.02)
    assert float(total) == pytest.approx(1.5 * 0.02 - 200 * 0.02)
    # only_positive clips the sum of the other terms at 0, termination is added after
    c2 = ctx(lin_vel=jnp.array([0.0, 0.0, 0.0]), command=jnp.array([0.5, 0.0, 0.0]))
    total, _ = R.compute_reward(c2, {"tracking_lin": 0.001, "stuck": -1.0}, CFG, only_positive=True)
    assert float(total) == 0.0


def test_unknown_reward_term_is_named():
    with pytest.raises(ValueError, match="tracking_lni"):
        R.check_scales({"tracking_lni": 1.0}, "go1")
