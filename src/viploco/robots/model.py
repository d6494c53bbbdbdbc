"""Build the env-ready MuJoCo/MJX model of a robot.

The robot MJCF is self-contained (position/velocity actuators, for the viewer).
The env instead computes joint torques itself (PD with per-env randomised gains
and motor strength, as legged_gym does), so the actuators are turned into plain
torque motors here, with ``ctrlrange = ±torque_limit``. A floor plane and ``K``
terrain box slots are added to the world body; their pose and size are per-env
model fields that the env streams in (see ``viploco.env.tile_terrain``). The slots are
either one shared window (every colliding body against every slot) or, with feet-only
solver contacts, a few slots per foot that collide with that foot alone (collision bits
``FOOT_SLOT_BIT0 << foot``), so the solver's candidate pairs grow with feet x slots-per-foot
instead of feet x all slots.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from viploco.robots.spec import RobotSpec, RobotSpecError
from viploco.terrain.tiles import PARKED_Z

# Collision groups (bit masks) shared with the robot MJCFs (robots/*/README.md).
FOOT_BIT, PENALTY_BIT, TERMINATION_BIT = 1, 2, 4
TERRAIN_CONTYPE = FOOT_BIT | PENALTY_BIT | TERMINATION_BIT
FOOT_SLOT_BIT0 = 8
"""Per-foot terrain slots: foot i and its own slots share the bit ``FOOT_SLOT_BIT0 << i``."""
MAX_SLOT_FEET = 28
"""Feet that can have their own slots (bits 3..30 of MuJoCo's int32 collision masks)."""


@dataclasses.dataclass(frozen=True)
class PhysicsConfig:
    """Simulation settings (fact sheet B: dt 5 ms, decimation 4)."""

    timestep: float = 0.005
    """Physics step [s]."""
    decimation: int = 4
    """Physics steps per policy step (policy dt = timestep * decimation)."""
    solver_iterations: int = 2
    """Newton solver iterations (MJX cost grows with it). 1 let some Go1 envs bounce over
    at landing (CPU test, 2026-12-12); 2 is the smallest stable value found."""
    ls_iterations: int = 5
    """Line-search iterations."""
    collide_penalty_bodies: bool = False
    """Whether the solver collides penalty-body geoms (thighs/calves, shins/tarsi, knees/hips)
    with the terrain. Off (default, "feet-only contacts"): their contacts come from a geometric
    test against the same terrain (viploco.env.proximity) for the collision penalty, and the
    env runs 1.4x faster on mixed terrain (H100, experiments/bench/NOTES.md, session 3) with
    the same learning curve per iteration; but a knee can pass through a stair nose or a tilt
    wall, paying only the penalty. viploco-eval turns both switches on (--full-contacts)."""
    collide_termination_bodies: bool = False
    """Whether the solver collides termination-body geoms (trunk/pelvis/base) with the terrain.
    Off (default): touching the terrain is detected geometrically and ends the episode."""
    reuse_mass_factor: bool = True
    """Skip the implicitfast integrator's second Cholesky factorisation of the mass matrix
    where it repeats the forward pass's (no damping, no velocity-dependent actuators:
    viploco.env.integrator). The same result bit for bit; one of five 18 x 18 factorisations
    per Go1 physics step fewer. False: plain ``mjx.step``."""
    solver_fixed_trips: bool = True
    """Run the constraint solver's loop for exactly ``solver_iterations`` trips, each kept only
    where MJX's exit test still asks for it (viploco.env.fixed_solver), instead of MJX's
    ``while_loop``, whose data-dependent exit makes a GPU wait on the host before every trip.
    The same physics bit for bit (on the CPU; batched, as the env runs, or not). False: MJX's
    loop."""
    unrolled_cholesky: bool = True
    """Do every n x n Cholesky solve of the physics step (the mass matrix's, and the Newton
    solver's Hessian systems in every trip) with viploco.env.spd_solve: on a GPU one
    Pallas (Triton) kernel per batch instead of XLA's batched Cholesky (cuSOLVER) and
    triangular solves (cuBLAS), which took 31 ms of an H100 training iteration in session 41.
    On a GPU equal to MJX's solves up to float rounding, not bit for bit. H100, session 43,
    one machine: a training iteration 0.383 against 0.419 s, the env +12.1 %
    (experiments/results/gpu_h100_2026-12-25_s43/). Off a GPU the solves stay XLA's Cholesky
    (LAPACK), and the physics is MJX's bit for bit (tests/env/test_spd_solve.py): no cost on
    the CPU. ``mjx.Data.qLD`` is not updated. The default since session 42; runs saved
    before keep it off (viploco.training.config.ADDED_KEYS). Needs ``solver_fixed_trips``. With
    envs sharded over devices each device solves its own."""
    max_contact_points: int = 32
    """Cap on contacts passed to the solver (MJX numeric ``max_contact_points``: the nearest
    ones are kept); -1 = no cap. Flat ground has fewer candidates (no effect); on tiles it
    halved the step cost on CPU (experiments/bench/NOTES.md)."""

    def __post_init__(self) -> None:
        if self.timestep <= 0 or self.decimation < 1:
            raise ValueError("PhysicsConfig: timestep must be > 0 and decimation >= 1")
        if self.solver_iterations < 1 or self.ls_iterations < 1:
            raise ValueError("PhysicsConfig: solver_iterations and ls_iterations must be >= 1")
        if self.unrolled_cholesky and not self.solver_fixed_trips:
            raise ValueError("PhysicsConfig: unrolled_cholesky (on by default) needs "
                             "solver_fixed_trips; with --env.physics.no-solver-fixed-trips also "
                             "pass --env.physics.no-unrolled-cholesky")

    @property
    def policy_dt(self) -> float:
        return self.timestep * self.decimation


@dataclasses.dataclass(frozen=True)
class RobotIndex:
    """Static (numpy) indices into the compiled model, resolved from the spec names."""

    qpos_joint: np.ndarray
    """(nj,) qpos addresses of the actuated joints, spec order."""
    qvel_joint: np.ndarray
    """(nj,) qvel addresses of the actuated joints, spec order."""
    joint_range: np.ndarray
    """(nj, 2) joint position limits [rad] (±inf for unlimited joints)."""
    base_body: int
    foot_geoms: np.ndarray
    """(nf,) geom ids of the feet."""
    penalty_geoms: np.ndarray
    """geom ids with the penalty collision bit."""
    penalty_geom_body: np.ndarray
    """Index into ``spec.penalty_bodies`` for each penalty geom."""
    termination_geoms: np.ndarray
    floor_geom: int
    terrain_geoms: np.ndarray
    """(K,) geom ids of the streamed terrain box slots."""
    terrain_slot_foot: np.ndarray
    """(K,) which foot (index into ``foot_geoms``) each slot belongs to; -1 = shared window
    slot (colliding with every colliding body)."""
    foot_home_offset: np.ndarray
    """(nf, 3) foot geom centres in the base frame at the ``home`` pose [m] (where the feet
    are when an episode starts, before any physics step has placed them)."""
    camera_site: int
    imu_site: int
    home_qpos: np.ndarray
    """(nq,) qpos of the ``home`` keyframe (or nominal pose)."""


def _named(m: mujoco.MjModel, objtype: mujoco.mjtObj, name: str, what: str, spec: RobotSpec) -> int:
    idx = mujoco.mj_name2id(m, objtype, name)
    if idx < 0:
        raise RobotSpecError(
            f"robot {spec.name!r}: {what} {name!r} from spec.toml is not in {spec.mjcf}; "
            "fix the name in spec.toml or the MJCF")
    return idx


def feet_only(physics: PhysicsConfig) -> bool:
    """True when the solver collides only the feet with the terrain."""
    return not (physics.collide_penalty_bodies or physics.collide_termination_bodies)


def build_mj_model(spec: RobotSpec, physics: PhysicsConfig, terrain_slots: int = 0,
                   slots_per_foot: int = 0) -> tuple[mujoco.MjModel, RobotIndex]:
    """Compile the robot plus floor and terrain box geoms into an env-ready MjModel.

    ``terrain_slots`` shared window slots (every colliding body against each), or, when
    ``slots_per_foot > 0`` (needs feet-only contacts, :func:`feet_only`), ``slots_per_foot``
    slots for each foot that collide with that foot only; the terrain decides
    (``TerrainHooks.physics_slots`` / ``slots_per_foot``).
    """
    if terrain_slots < 0 or slots_per_foot < 0:
        raise ValueError("build_mj_model: terrain_slots and slots_per_foot must be >= 0")
    if slots_per_foot and terrain_slots:
        raise ValueError("build_mj_model: give terrain_slots (shared window) or slots_per_foot "
                         "(per-foot slots), not both")
    if slots_per_foot and not feet_only(physics):
        raise ValueError("build_mj_model: per-foot terrain slots need feet-only solver contacts "
                         "(PhysicsConfig.collide_penalty_bodies/collide_termination_bodies "
                         "False); use the shared window (slots_per_foot=0) otherwise")
    nfeet = len(spec.feet_geoms)
    if slots_per_foot and nfeet > MAX_SLOT_FEET:
        raise RobotSpecError(f"robot {spec.name!r}: {nfeet} feet; per-foot terrain slots "
                             f"support at most {MAX_SLOT_FEET} (use the shared window)")
    slot_foot = (np.repeat(np.arange(nfeet), slots_per_foot) if slots_per_foot
                 else np.full(terrain_slots, -1))
    ms = mujoco.MjSpec.from_file(str(spec.mjcf_path))
    world = ms.worldbody
    world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], pos=[0, 0, 0],
        contype=TERRAIN_CONTYPE, conaffinity=0, friction=[1.0, 0.005, 0.0001], rgba=[0.5, 0.55, 0.6, 1])
    for i, foot in enumerate(slot_foot):
        world.add_geom(
            name=f"terrain_box_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.1, 0.1],
            pos=[0, 0, PARKED_Z - 10.0 * i],
            contype=TERRAIN_CONTYPE if foot < 0 else FOOT_SLOT_BIT0 << int(foot), conaffinity=0,
            friction=[1.0, 0.005, 0.0001], rgba=[0.6, 0.5, 0.4, 1])
    if not ms.materials:
        ms.add_material(name="viploco_default")  # mjx.ray needs a material (design.md)
    ms.option.timestep = physics.timestep
    ms.option.iterations = physics.solver_iterations
    ms.option.ls_iterations = physics.ls_iterations
    ms.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    ms.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    if physics.max_contact_points > 0:
        ms.add_numeric(name="max_contact_points", data=[float(physics.max_contact_points)])
    m = ms.compile()

    # Joints, in spec order.
    jids = [_named(m, mujoco.mjtObj.mjOBJ_JOINT, n, "joint", spec) for n in spec.joint_names]
    qpos_joint = np.array([m.jnt_qposadr[j] for j in jids])
    qvel_joint = np.array([m.jnt_dofadr[j] for j in jids])
    joint_range = np.where(m.jnt_limited[jids, None].astype(bool), m.jnt_range[jids],
                           np.array([-np.inf, np.inf]))

    # Actuators -> torque motors in spec order (the env computes PD torques).
    if m.nu != spec.num_joints:
        raise RobotSpecError(
            f"robot {spec.name!r}: {spec.mjcf} has {m.nu} actuators but spec.toml lists "
            f"{spec.num_joints} joints; give every joint one actuator")
    for a in range(m.nu):
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT or m.actuator_trnid[a, 0] != jids[a]:
            raise RobotSpecError(
                f"robot {spec.name!r}: actuator {a} does not drive joint {spec.joint_names[a]!r}; "
                "order the actuators as joints.names in spec.toml")
    m.actuator_gaintype[:] = mujoco.mjtGain.mjGAIN_FIXED
    m.actuator_gainprm[:] = 0.0
    m.actuator_gainprm[:, 0] = 1.0
    m.actuator_biastype[:] = mujoco.mjtBias.mjBIAS_NONE
    m.actuator_biasprm[:] = 0.0
    m.actuator_ctrllimited[:] = 1
    lim = np.asarray(spec.torque_limit)
    m.actuator_ctrlrange[:] = np.stack([-lim, lim], axis=1)
    m.actuator_forcelimited[:] = 0

    base = _named(m, mujoco.mjtObj.mjOBJ_BODY, spec.base_body, "base body", spec)
    if m.body_jntnum[base] != 1 or m.jnt_type[m.body_jntadr[base]] != mujoco.mjtJoint.mjJNT_FREE:
        raise RobotSpecError(f"robot {spec.name!r}: base body {spec.base_body!r} needs a freejoint")
    foot_geoms = np.array([_named(m, mujoco.mjtObj.mjOBJ_GEOM, n, "foot geom", spec)
                           for n in spec.feet_geoms])
    # Feet win friction mixing, so per-env foot friction DR applies to foot-terrain contacts.
    m.geom_priority[foot_geoms] = 1
    if slots_per_foot:
        robot = m.geom_bodyid != 0
        high = (m.geom_contype[robot] | m.geom_conaffinity[robot]) & ~TERRAIN_CONTYPE
        if np.any(high):
            raise RobotSpecError(
                f"robot {spec.name!r}: {spec.mjcf} uses collision bits >= {FOOT_SLOT_BIT0}, which "
                "the env reserves for per-foot terrain slots; use only bits 1/2/4 (feet, "
                "penalty, termination bodies)")
        for i, g in enumerate(foot_geoms):
            m.geom_conaffinity[g] |= FOOT_SLOT_BIT0 << i

    pen_bodies = [_named(m, mujoco.mjtObj.mjOBJ_BODY, n, "penalty body", spec)
                  for n in spec.penalty_bodies]
    term_bodies = [_named(m, mujoco.mjtObj.mjOBJ_BODY, n, "termination body", spec)
                   for n in spec.termination_bodies]
    pen_geoms, pen_owner = [], []
    for g in range(m.ngeom):
        if m.geom_bodyid[g] in pen_bodies and m.geom_conaffinity[g] & PENALTY_BIT:
            pen_geoms.append(g)
            pen_owner.append(pen_bodies.index(m.geom_bodyid[g]))
    term_geoms = [g for g in range(m.ngeom)
                  if m.geom_bodyid[g] in term_bodies and m.geom_conaffinity[g] & TERMINATION_BIT]
    if not physics.collide_penalty_bodies:
        m.geom_conaffinity[pen_geoms] = 0
    if not physics.collide_termination_bodies:
        m.geom_conaffinity[term_geoms] = 0

    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    terrain = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"terrain_box_{i}")
                        for i in range(len(slot_foot))], dtype=np.int64)
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
    if key >= 0:
        home = m.key_qpos[key].copy()
    else:
        home = m.qpos0.copy()
        home[qpos_joint] = spec.nominal_q
        home[2] = spec.nominal_base_height
    d = mujoco.MjData(m)
    d.qpos[:] = home
    mujoco.mj_kinematics(m, d)
    foot_offset = (d.geom_xpos[foot_geoms] - d.xpos[base]) @ d.xmat[base].reshape(3, 3)
    index = RobotIndex(
        qpos_joint=qpos_joint, qvel_joint=qvel_joint, joint_range=joint_range, base_body=base,
        foot_geoms=foot_geoms, penalty_geoms=np.array(pen_geoms, dtype=np.int64),
        penalty_geom_body=np.array(pen_owner, dtype=np.int64),
        termination_geoms=np.array(term_geoms, dtype=np.int64), floor_geom=floor,
        terrain_geoms=terrain, terrain_slot_foot=slot_foot.astype(np.int64),
        foot_home_offset=foot_offset,
        camera_site=_named(m, mujoco.mjtObj.mjOBJ_SITE, spec.camera_site, "camera site", spec),
        imu_site=_named(m, mujoco.mjtObj.mjOBJ_SITE, spec.imu_site, "imu site", spec),
        home_qpos=home,
    )
    return m, index
