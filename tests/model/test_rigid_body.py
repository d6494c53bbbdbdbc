"""Explicit (and semi-implicit) Euler rigid-body prior, hand-derived values."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from viploco.model.rigid_body import GRAVITY, euler_rates, rigid_body_step, split_com_state

NJ, DT = 3, 0.1
ONE, UNIT_I = jnp.asarray(1.0), jnp.ones(3)


def state(pos=(0.0, 0.0, 0.3), rpy=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0),
          q=(0.1, -0.2, 0.3), qd=(0.0, 0.0, 0.0)) -> jax.Array:
    return jnp.asarray(pos + rpy + vel + omega + q + qd, dtype=jnp.float32)


_jit_step = jax.jit(rigid_body_step, static_argnames=("dt", "semi_implicit"))  # one per mode


def step(x, force=(0.0, 0.0, 0.0), torque=(0.0, 0.0, 0.0), dqd=(0.0,) * NJ, mass=ONE,
         inertia=UNIT_I, semi_implicit=False):
    f32 = lambda v: jnp.asarray(v, jnp.float32)
    return _jit_step(x, f32(force), f32(torque), f32(dqd), f32(mass), f32(inertia), dt=DT,
                     semi_implicit=semi_implicit)


def test_zero_velocity_zero_force_keeps_position_and_free_falls() -> None:
    x0 = state()
    x1 = step(x0)
    pos, rpy, vel, omega, q, qd = split_com_state(x1)
    np.testing.assert_allclose(pos, [0.0, 0.0, 0.3], atol=1e-7)
    np.testing.assert_allclose(vel, [0.0, 0.0, GRAVITY[2] * DT], rtol=1e-6)  # dv = g dt
    np.testing.assert_allclose(rpy, 0.0, atol=1e-7)
    np.testing.assert_allclose(omega, 0.0, atol=1e-7)
    np.testing.assert_allclose(q, [0.1, -0.2, 0.3], atol=1e-7)
    # second step of explicit Euler: z drops by |g| dt^2
    z2 = split_com_state(step(x1))[0][2]
    np.testing.assert_allclose(z2, 0.3 + GRAVITY[2] * DT * DT, rtol=1e-6)


def test_constant_velocity_moves_by_v_dt() -> None:
    v, mass = (0.5, -0.2, 0.1), 2.0
    hover = (0.0, 0.0, -GRAVITY[2] * mass)  # cancels gravity
    x = state(vel=v)
    for n in range(1, 4):
        x = step(x, force=hover, mass=mass)
        pos, _, vel, *_ = split_com_state(x)
        np.testing.assert_allclose(pos, np.array([0.0, 0.0, 0.3]) + n * DT * np.array(v),
                                   rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(vel, v, rtol=1e-6)


def test_force_divided_by_mass() -> None:
    x1 = step(state(), force=(2.0, 0.0, 0.0), mass=4.0)
    np.testing.assert_allclose(split_com_state(x1)[2], [0.5 * DT, 0.0, GRAVITY[2] * DT],
                               rtol=1e-6)


def test_euler_rates_hand_values() -> None:
    # level attitude: body rates are Euler rates
    np.testing.assert_allclose(euler_rates(jnp.zeros(3), jnp.array([0.1, 0.2, 0.3])),
                               [0.1, 0.2, 0.3], rtol=1e-6)
    # roll = 90 deg: body y spins the yaw, body z spins the pitch backwards
    rates = euler_rates(jnp.array([math.pi / 2, 0.0, 0.0]), jnp.array([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(rates, [0.0, -2.0, 1.0], atol=1e-6)
    # pitch = 90 deg stays finite
    assert np.isfinite(euler_rates(jnp.array([0.0, math.pi / 2, 0.0]), jnp.ones(3))).all()


def test_yaw_rate_integrates() -> None:
    x1 = step(state(omega=(0.0, 0.0, 0.5)))
    np.testing.assert_allclose(split_com_state(x1)[1], [0.0, 0.0, 0.5 * DT], atol=1e-7)


def test_torque_and_gyroscopic_term() -> None:
    inertia = jnp.array([1.0, 2.0, 3.0])
    # w = (1, 1, 0): w x (I w) = (1, 1, 0) x (1, 2, 0) = (0, 0, 1)
    x1 = step(state(omega=(1.0, 1.0, 0.0)), inertia=inertia)
    np.testing.assert_allclose(split_com_state(x1)[3], [1.0, 1.0, -DT / 3.0], rtol=1e-6)
    x1 = step(state(), torque=(2.0, 0.0, 3.0), inertia=inertia)
    np.testing.assert_allclose(split_com_state(x1)[3], [2.0 * DT, 0.0, DT], rtol=1e-6)


def test_joints() -> None:
    x1 = step(state(qd=(1.0, -2.0, 0.5)), dqd=(0.1, 0.2, -0.5))
    _, _, _, _, q, qd = split_com_state(x1)
    np.testing.assert_allclose(q, [0.1 + DT, -0.2 - 2 * DT, 0.3 + 0.5 * DT], rtol=1e-6)
    np.testing.assert_allclose(qd, [1.1, -1.8, 0.0], atol=1e-6)


def test_semi_implicit_positions_integrate_the_new_velocities() -> None:
    x0 = state(vel=(0.5, 0.0, 0.0), omega=(0.0, 0.0, 0.5), qd=(1.0, -2.0, 0.5))
    force, torque, dqd = (2.0, 0.0, -GRAVITY[2]), (0.0, 0.0, 1.0), (0.1, 0.2, -0.5)
    x1 = step(x0, force=force, torque=torque, dqd=dqd, semi_implicit=True)
    pos, rpy, vel, omega, q, qd = split_com_state(x1)
    # velocities as in the explicit step: v' = v + dt (F/m + g), w' = w + dt tau / I
    np.testing.assert_allclose(vel, [0.5 + 2.0 * DT, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(omega, [0.0, 0.0, 0.5 + DT], atol=1e-6)
    np.testing.assert_allclose(qd, [1.1, -1.8, 0.0], atol=1e-6)
    # positions from the new velocities: 0.7 m/s, 0.6 rad/s, (1.1, -1.8, 0) rad/s
    np.testing.assert_allclose(pos, [0.7 * DT, 0.0, 0.3], atol=1e-6)
    np.testing.assert_allclose(rpy, [0.0, 0.0, 0.6 * DT], atol=1e-6)
    np.testing.assert_allclose(q, [0.1 + 1.1 * DT, -0.2 - 1.8 * DT, 0.3], atol=1e-6)
    # the explicit step of the same inputs moves the positions by the old velocities
    pos_e, rpy_e, vel_e, _, q_e, _ = split_com_state(step(x0, force=force, torque=torque, dqd=dqd))
    np.testing.assert_allclose(pos_e, [0.5 * DT, 0.0, 0.3], atol=1e-6)
    np.testing.assert_allclose(rpy_e, [0.0, 0.0, 0.5 * DT], atol=1e-6)
    np.testing.assert_allclose(q_e, [0.1 + DT, -0.2 - 2 * DT, 0.3 + 0.5 * DT], atol=1e-6)
    np.testing.assert_allclose(vel_e, vel, atol=1e-7)


def test_batched_under_vmap_and_jit() -> None:
    xs = jnp.stack([state(vel=(float(i), 0.0, 0.0)) for i in range(4)])
    f = jax.jit(jax.vmap(lambda x: rigid_body_step(
        x, jnp.array([0.0, 0.0, 9.81]), jnp.zeros(3), jnp.zeros(NJ), ONE, UNIT_I, DT)))
    out = f(xs)
    assert out.shape == (4, 12 + 2 * NJ)
    np.testing.assert_allclose(out[:, 0], np.arange(4) * DT, rtol=1e-6)
