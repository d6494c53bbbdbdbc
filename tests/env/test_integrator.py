"""The physics step without implicitfast's repeated factorisation equals ``mjx.step``."""


import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from viploco.env.factory import build_env
from viploco.env.integrator import make_step, reuses_mass_factor, velocity_derivative_is_zero
from viploco.robots.model import PhysicsConfig

SUBSTEPS = 150  # 0.75 s: Go1 lands from its spawn height and stands in contact


def _pendulum(extra: str = "", integrator: str = "implicitfast") -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(f"""
<mujoco><option integrator="{integrator}"/><worldbody><body>
  <joint name="j" type="hinge" {extra}/><geom type="capsule" size="0.05" fromto="0 0 0 0 0 -1"/>
</body></worldbody><actuator><motor joint="j"/></actuator></mujoco>""")


@pytest.mark.parametrize("robot", ["go1", "cassie", "trona1w"])
def test_viploco_robots_qualify(robot):
    env = build_env(robot, "flat")
    assert reuses_mass_factor(env.mj_model)
    assert env.physics_step is not mjx.step
    off = build_env(robot, "flat", physics=PhysicsConfig(reuse_mass_factor=False,
                                                          solver_fixed_trips=False,
                                                          unrolled_cholesky=False))
    assert off.physics_step is mjx.step


def test_damping_velocity_actuators_and_other_integrators_keep_mjx_step():
    assert reuses_mass_factor(_pendulum())
    assert not velocity_derivative_is_zero(_pendulum('damping="0.1"'))
    m = mujoco.MjModel.from_xml_string("""
<mujoco><option integrator="implicitfast"/><worldbody><body>
  <joint name="j" type="hinge"/><geom type="sphere" size="0.1"/>
</body></worldbody><actuator><velocity joint="j" kv="2"/></actuator></mujoco>""")
    assert not velocity_derivative_is_zero(m)          # affine bias with a velocity term
    assert make_step(m, True) is mjx.step
    assert make_step(_pendulum(integrator="Euler"), True) is mjx.step
    assert make_step(_pendulum(), False) is mjx.step


def test_step_is_bitwise_mjx_step_on_terrain_with_contacts():
    env = build_env("go1", "mixed")
    sys, c = env.sys, env.c
    d0 = env.reset(jax.random.PRNGKey(3)).data
    noise = 0.3 * jax.random.normal(jax.random.PRNGKey(4), (SUBSTEPS, env.action_size))

    def rollout(step):
        def body(d, u):
            q, qd = d.qpos[c.qpos_joint], d.qvel[c.qvel_joint]
            tau = jnp.clip(c.kp * (c.q0 + u - q) - c.kd * qd, -c.torque_limit, c.torque_limit)
            return step(sys, d.replace(ctrl=tau)), None
        return jax.jit(lambda d: jax.lax.scan(body, d, noise)[0])(d0)

    a, b = rollout(mjx.step), rollout(env.physics_step)
    assert float(jnp.abs(a._impl.efc_force).max()) > 1.0    # the solver had contacts to work on
    assert np.isfinite(np.asarray(a.qpos)).all()
    # every field bit for bit, but the mass matrix's factor: the default step
    # (PhysicsConfig.unrolled_cholesky) solves without storing it
    for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(a), jax.tree.leaves(b),
                            strict=True):
        if jax.tree_util.keystr(path) == "._impl.qLD":
            continue
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y),
                                      err_msg=jax.tree_util.keystr(path))
