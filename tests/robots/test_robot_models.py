"""The three robot MJCFs agree with their spec.toml and behave physically.

Plain-MuJoCo checks run per robot (cheap). The MJX check compiles ONE model that holds
all three robots (attached side by side, each standing on its own box platform), so the
suite pays for a single ``jit(mjx.step)`` compilation.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from viploco.robots.spec import RobotSpec, load_spec

ROBOTS = ("go1", "cassie", "trona1w")
PRIMITIVES = {int(t) for t in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE,
                                mujoco.mjtGeom.mjGEOM_BOX)}
MASK_FOOT, MASK_PENALTY, MASK_TERMINATION = 1, 2, 4


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request: pytest.FixtureRequest) -> tuple[RobotSpec, mujoco.MjModel]:
    spec = load_spec(request.param)
    return spec, mujoco.MjModel.from_xml_path(str(spec.mjcf_path))


def _id(m: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(m, kind, name)
    assert i >= 0, f"{kind.name} '{name}' missing from the MJCF"
    return i


def _home(m: mujoco.MjModel) -> mujoco.MjData:
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, _id(m, mujoco.mjtObj.mjOBJ_KEY, "home"))
    mujoco.mj_forward(m, d)
    return d


def _lowest_point(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> float:
    """World z of the lowest point of a sphere/capsule geom."""
    r = m.geom_size[g][0]
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
        return float(d.geom_xpos[g][2] - r)
    axis_z = d.geom_xmat[g].reshape(3, 3)[2, 2]
    return float(d.geom_xpos[g][2] - abs(axis_z) * m.geom_size[g][1] - r)


# ---------------------------------------------------------------------------- names, order


def test_spec_names_exist(robot: tuple[RobotSpec, mujoco.MjModel]) -> None:
    spec, m = robot
    for j in spec.joint_names:
        assert m.jnt_type[_id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] == mujoco.mjtJoint.mjJNT_HINGE
    base = _id(m, mujoco.mjtObj.mjOBJ_BODY, spec.base_body)
    assert m.body_parentid[base] == 0
    assert m.jnt_type[m.body_jntadr[base]] == mujoco.mjtJoint.mjJNT_FREE
    for b in spec.penalty_bodies + spec.termination_bodies:
        _id(m, mujoco.mjtObj.mjOBJ_BODY, b)
    for g in spec.feet_geoms:
        _id(m, mujoco.mjtObj.mjOBJ_GEOM, g)
        _id(m, mujoco.mjtObj.mjOBJ_SITE, f"{g}_site")
    for s in (spec.imu_site, spec.camera_site):
        assert m.site_bodyid[_id(m, mujoco.mjtObj.mjOBJ_SITE, s)] == base
    assert m.njnt == 1 + spec.num_joints  # nothing unactuated besides the free joint


def test_actuators_follow_spec_order_and_gains(robot: tuple[RobotSpec, mujoco.MjModel]) -> None:
    spec, m = robot
    assert m.nu == spec.num_joints
    for i, name in enumerate(spec.joint_names):
        assert m.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT
        assert m.joint(m.actuator_trnid[i, 0]).name == name
        gain, bias = m.actuator_gainprm[i], m.actuator_biasprm[i]
        if spec.joint_kinds[i] == "position":  # force = kp (ctrl - q) - kd qdot
            np.testing.assert_allclose([gain[0], bias[1], bias[2]],
                                       [spec.kp[i], -spec.kp[i], -spec.kd[i]])
        else:  # velocity servo: force = kd (ctrl - qdot)
            np.testing.assert_allclose([gain[0], bias[1], bias[2]], [spec.kd[i], 0.0, -spec.kd[i]])
        assert m.actuator_forcelimited[i]
        tau = spec.torque_limit[i]
        np.testing.assert_allclose(m.actuator_forcerange[i], [-tau, tau])


def test_unbounded_joints_are_the_unlimited_hinges(robot: tuple[RobotSpec, mujoco.MjModel]
                                                   ) -> None:
    """The internal model anchors the angles of ``spec.unbounded_joints`` (wheels): exactly
    the joints whose MJCF hinge has no range."""
    spec, m = robot
    unlimited = tuple(i for i, name in enumerate(spec.joint_names)
                      if not m.jnt_limited[_id(m, mujoco.mjtObj.mjOBJ_JOINT, name)])
    assert spec.unbounded_joints == unlimited
    assert (len(unlimited) == 2) == (spec.name == "trona1w")


def test_total_mass_matches_fact_sheet(robot: tuple[RobotSpec, mujoco.MjModel]) -> None:
    spec, m = robot
    assert abs(m.body_mass.sum() - spec.total_mass) <= 0.05 * spec.total_mass
    assert abs(m.body_mass.sum() - spec.total_mass) <= 0.01  # in fact it is the sheet's sum


def test_simulation_options(robot: tuple[RobotSpec, mujoco.MjModel]) -> None:
    _, m = robot
    assert m.opt.timestep == 0.005
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


# ---------------------------------------------------------------------------- collision


def test_collision_geoms_and_masks(robot: tuple[RobotSpec, mujoco.MjModel]) -> None:
    spec, m = robot
    groups = spec.penalty_bodies + spec.termination_bodies
    bid = {n: _id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in groups}
    feet = {_id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in spec.feet_geoms}
    per_body: dict[int, int] = {}
    for g in range(m.ngeom):
        if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
            continue
        assert int(m.geom_type[g]) in PRIMITIVES, f"geom {m.geom(g).name}: not a primitive"
        assert m.geom_contype[g] == 0, "robot geoms must not self-collide"
        b = m.geom_bodyid[g]
        if g in feet:
            want = MASK_FOOT
        elif b in (bid[n] for n in spec.penalty_bodies):
            want = MASK_PENALTY
        elif b in (bid[n] for n in spec.termination_bodies):
            want = MASK_TERMINATION
        else:
            raise AssertionError(f"geom {m.geom(g).name} collides but its body is in no group")
        assert m.geom_conaffinity[g] == want, m.geom(g).name
        per_body[b] = per_body.get(b, 0) + 1
    for name, b in bid.items():
        assert per_body.get(b, 0) >= 1, f"body {name} has no collision geom"
    # exactly one collision geom per foot body
    for g in feet:
        same_body = m.geom_bodyid == m.geom_bodyid[g]
        assert int(np.sum(same_body & (m.geom_conaffinity == MASK_FOOT))) == 1


def test_scene_floor_and_material(robot: tuple[RobotSpec, mujoco.MjModel]) -> None:
    spec, _ = robot
    s = mujoco.MjModel.from_xml_path(str(spec.scene_path))
    floor = _id(s, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert s.geom_type[floor] == mujoco.mjtGeom.mjGEOM_PLANE
    assert (s.geom_contype[floor], s.geom_conaffinity[floor]) == (7, 0)
    assert s.nmat >= 1 and s.nlight >= 1


def test_feet_shapes() -> None:
    go1 = mujoco.MjModel.from_xml_path(str(load_spec("go1").mjcf_path))
    g = go1.geom("FR_foot")
    assert g.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE and g.size[0] == pytest.approx(0.02)
    cassie = mujoco.MjModel.from_xml_path(str(load_spec("cassie").mjcf_path))
    g = cassie.geom("left_toe")  # the sheet's toe cylinder (r .02, length .125) as a capsule
    assert g.type[0] == mujoco.mjtGeom.mjGEOM_CAPSULE
    np.testing.assert_allclose(g.size[:2], [0.02, 0.0625], atol=1e-6)
    tron = mujoco.MjModel.from_xml_path(str(load_spec("trona1w").mjcf_path))
    g = tron.geom("wheel_L")  # wheel radius .127
    assert g.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE and g.size[0] == pytest.approx(0.127)


# ---------------------------------------------------------------------------- sites, home


def test_camera_site_pose(robot: tuple[RobotSpec, mujoco.MjModel]) -> None:
    spec, m = robot
    s = m.site(spec.camera_site)
    np.testing.assert_allclose(s.pos, spec.camera.pos, atol=1e-9)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, s.quat)
    p = spec.camera_pitch_rad  # optical axis = site x, pitched down by p about base y
    np.testing.assert_allclose(mat.reshape(3, 3)[:, 0], [math.cos(p), 0.0, -math.sin(p)], atol=1e-6)
    np.testing.assert_allclose(mat.reshape(3, 3)[:, 1], [0.0, 1.0, 0.0], atol=1e-6)


def test_home_keyframe_matches_spec(robot: tuple[RobotSpec, mujoco.MjModel]) -> None:
    spec, m = robot
    d = _home(m)
    qadr = [m.jnt_qposadr[m.joint(j).id] for j in spec.joint_names]
    np.testing.assert_allclose(d.qpos[qadr], spec.nominal_q, atol=1e-12)
    want_ctrl = [q if k == "position" else 0.0 for q, k in zip(spec.nominal_q, spec.joint_kinds)]
    np.testing.assert_allclose(d.ctrl, want_ctrl, atol=1e-12)
    base = m.body(spec.base_body).id
    assert d.xpos[base][2] == pytest.approx(spec.nominal_base_height, abs=1e-3)
    # feet exactly on the floor (z = 0) at the nominal height
    for g in spec.feet_geoms:
        assert _lowest_point(m, d, m.geom(g).id) == pytest.approx(0.0, abs=1e-3), g
    assert spec.spawn_height >= spec.nominal_base_height


def _stance(spec: RobotSpec, hold_base: bool, brake_wheels: bool, seconds: float = 2.0
            ) -> tuple[np.ndarray, np.ndarray]:
    """Run the home key in plain MuJoCo on the flat scene; return (base z, base up·z) per step.

    ``hold_base`` adds a stabiliser on the base that fixes its horizontal position and
    attitude (a force in x/y and a torque; never a vertical force, so the legs carry the
    full weight). ``brake_wheels`` turns the wheel velocity servos into stiff brakes.
    """
    m = mujoco.MjModel.from_xml_path(str(spec.scene_path))
    if brake_wheels:
        for i, k in enumerate(spec.joint_kinds):
            if k == "velocity":
                m.actuator_gainprm[i, 0], m.actuator_biasprm[i, 2] = 200.0, -200.0
    d = _home(m)
    b = m.body(spec.base_body).id
    xy0 = d.xipos[b][:2].copy()
    z, up = [], []
    for _ in range(round(seconds / m.opt.timestep)):
        if hold_base:
            zaxis = d.xmat[b].reshape(3, 3)[:, 2]
            d.xfrc_applied[b, 3:] = 1000.0 * np.cross(zaxis, [0.0, 0.0, 1.0]) - 10.0 * d.cvel[b][:3]
            d.xfrc_applied[b, :2] = -5000.0 * (d.xipos[b][:2] - xy0) - 200.0 * d.cvel[b][3:5]
        mujoco.mj_step(m, d)
        z.append(d.xpos[b][2])
        up.append(d.xmat[b][8])
    return np.array(z), np.array(up)


# Go1 stands on its own. The bipeds cannot under a constant PD target (README): Cassie's
# toe stiffness (2 x 40 N m/rad) is below its toppling stiffness m g h ~ 250 N m/rad, and a
# two-wheeled robot is an inverted pendulum whose rolling wheels also let its legs buckle.
# For them the test holds base x/y and attitude (weight still on the legs) and, for the
# wheels, brakes them: this checks leg strength and standing height, not balance.
STANCE = {"go1": (False, False), "cassie": (True, False), "trona1w": (True, True)}


@pytest.mark.parametrize("name", ROBOTS)
def test_home_keyframe_stands_for_two_seconds(name: str) -> None:
    spec = load_spec(name)
    z, up = _stance(spec, *STANCE[name])
    assert np.all(np.abs(z - spec.nominal_base_height) <= 0.1 * spec.nominal_base_height)
    assert np.all(up > 0.98)
    assert np.all(np.diff(z[-100:]) > -1e-4)  # settled: not still sinking at 1.5-2 s


@pytest.mark.parametrize("name", ["cassie", "trona1w"])
def test_bipeds_do_not_balance_on_a_constant_pd_target(name: str) -> None:
    """Pins the README statement: without feedback the bipeds fall within 2 s."""
    z, up = _stance(load_spec(name), hold_base=False, brake_wheels=False)
    assert z[-1] < 0.5 * load_spec(name).nominal_base_height or up[-1] < 0.5


# ---------------------------------------------------------------------------- MJX


def test_mjx_put_model_per_robot(robot: tuple[RobotSpec, mujoco.MjModel]) -> None:
    spec, _ = robot
    m = mujoco.MjModel.from_xml_path(str(spec.scene_path))
    mx = mjx.put_model(m, impl="jax")
    assert mx.nu == spec.num_joints


PLATFORM_TOP = 0.1  # [m]


@pytest.fixture(scope="module")
def combined() -> tuple[mujoco.MjModel, dict[str, float]]:
    """All three robots side by side, each on a box platform that only feet collide with."""
    parent = mujoco.MjSpec()
    parent.option.timestep = 0.005
    parent.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    parent.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                              contype=7, conaffinity=0)
    x = {}
    for i, name in enumerate(ROBOTS):
        x[name] = 3.0 * i
        child = mujoco.MjSpec.from_file(str(load_spec(name).mjcf_path))
        frame = parent.worldbody.add_frame(pos=[x[name], 0, 0])
        parent.attach(child, frame=frame, prefix=f"{name}/")
        parent.worldbody.add_geom(name=f"{name}/platform", type=mujoco.mjtGeom.mjGEOM_BOX,
                                  size=[1.0, 1.0, PLATFORM_TOP / 2],
                                  pos=[x[name], 0, PLATFORM_TOP / 2],
                                  contype=MASK_FOOT, conaffinity=0)
    parent.add_material(name="grey")
    return parent.compile(), x


def _combined_home(m: mujoco.MjModel, x: dict[str, float]) -> mujoco.MjData:
    d = mujoco.MjData(m)
    for name in ROBOTS:
        sub = mujoco.MjModel.from_xml_path(str(load_spec(name).mjcf_path))
        sd = _home(sub)
        for j in range(sub.njnt):
            jj = m.joint(f"{name}/{sub.joint(j).name}")
            n = 7 if sub.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE else 1
            dst, src = jj.qposadr[0], sub.jnt_qposadr[j]
            d.qpos[dst:dst + n] = sd.qpos[src:src + n]
            if n == 7:
                d.qpos[dst] += x[name]
                d.qpos[dst + 2] += PLATFORM_TOP
        for a in range(sub.nu):
            d.ctrl[m.actuator(f"{name}/{sub.actuator(a).name}").id] = sd.ctrl[a]
    mujoco.mj_forward(m, d)
    return d


def test_mjx_step_from_home_feet_rest_on_boxes(
    combined: tuple[mujoco.MjModel, dict[str, float]],
) -> None:
    """20 MJX (JAX backend) steps: finite state, and every foot (spheres, capsules, wheel
    spheres) is held by its box platform instead of falling through (free fall would be
    49 mm in 0.1 s)."""
    m, x = combined
    d = _combined_home(m, x)
    mx = mjx.put_model(m, impl="jax")
    dx = mjx.put_data(m, d, impl="jax")
    run: Callable[[mjx.Model, mjx.Data], mjx.Data] = jax.jit(
        lambda mx, dx: jax.lax.fori_loop(0, 20, lambda _, s: mjx.step(mx, s), dx))
    dx = run(mx, dx)
    assert bool(jnp.all(jnp.isfinite(dx.qpos))) and bool(jnp.all(jnp.isfinite(dx.qvel)))
    # feet positions after 0.1 s, evaluated on the MJX state with plain MuJoCo kinematics
    d.qpos[:] = np.asarray(dx.qpos)
    mujoco.mj_kinematics(m, d)
    for name in ROBOTS:
        for g in load_spec(name).feet_geoms:
            low = _lowest_point(m, d, m.geom(f"{name}/{g}").id)
            assert PLATFORM_TOP - 0.004 < low < PLATFORM_TOP + 0.002, f"{name}/{g} at z={low:.4f}"
