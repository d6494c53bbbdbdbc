"""Robot specifications: robots are data.

A robot lives in ``robots/<name>/`` (repository root; wheels carry a copy as
``viploco/_robots``) and consists of

* ``<name>.xml`` — the robot MJCF (self-contained: position actuators for legs,
  velocity actuators for wheels, a ``home`` keyframe),
* ``scene.xml`` — robot + flat floor + light, for the MuJoCo viewer,
* ``spec.toml`` — the fields of :class:`RobotSpec` below,
* ``README.md`` — provenance of every number.

Adding a fourth robot means adding such a folder; no env code changes.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

JOINT_KINDS = ("position", "velocity")


class RobotSpecError(ValueError):
    """Raised for an unknown robot or a malformed ``spec.toml``."""


@dataclasses.dataclass(frozen=True)
class CameraSpec:
    """Depth camera mount, expressed in the base (root body) frame."""

    pos: tuple[float, float, float]
    """Mount position in the base frame [m]."""
    pitch_deg: float
    """Nominal downward pitch [deg], positive looks down."""
    pitch_noise_deg: float
    """Half-width of the per-episode uniform pitch noise [deg]."""
    far: float
    """Far clip distance [m]; depth is clipped to [0, far] then normalised."""


@dataclasses.dataclass(frozen=True)
class CommandSpec:
    """Command sampling ranges (fact sheet section B)."""

    vx: tuple[float, float]
    """Forward velocity command range [m/s]."""
    yaw_rate: tuple[float, float]
    """Yaw-rate command range for free-yaw tiles [rad/s]."""
    heading_gain: float = 0.5
    """Yaw-rate = clip(gain * wrap(heading_target - heading), yaw_rate)."""
    resample_s: float = 10.0
    """Command resampling period [s]."""
    zero_below: float = 0.2
    """Commands with ||cmd_xy|| <= this are set to zero [m/s]."""


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    """Everything the env needs to know about one robot.

    Arrays are per actuated joint in *policy order* (= ``joint_names``).
    """

    name: str
    root: Path
    """Folder holding the MJCF and this spec."""
    mjcf: str
    """Robot MJCF file name (relative to ``root``)."""
    scene: str
    """Scene MJCF file name (robot + floor + light)."""
    base_body: str
    """Name of the free-floating root body."""
    imu_site: str
    camera_site: str
    joint_names: tuple[str, ...]
    joint_kinds: tuple[str, ...]
    """"position" (PD to q0 + scale * a) or "velocity" (wheel, D to scale * a)."""
    nominal_q: tuple[float, ...]
    """Nominal joint positions q0 [rad] (wheels: 0)."""
    kp: tuple[float, ...]
    """Proportional gains [N m / rad] (0 for wheels)."""
    kd: tuple[float, ...]
    """Derivative gains [N m s / rad]."""
    torque_limit: tuple[float, ...]
    """Effort limits [N m]."""
    velocity_limit: tuple[float, ...]
    """Joint velocity limits [rad/s]."""
    action_scale: tuple[float, ...]
    """Position joints: rad per unit action; velocity joints: rad/s per unit action."""
    action_clip: float
    """Actions are clipped to [-action_clip, action_clip] before scaling."""
    nominal_base_height: float
    """Height of the base above flat ground when standing at q0 [m]."""
    spawn_height: float
    """Base height at reset, above the terrain at the spawn point [m]."""
    height_norm: float
    """Base height used to normalise scan dots [m] (fact sheet 'height-normalizing')."""
    feet_geoms: tuple[str, ...]
    """Collision geoms of the feet (spheres / wheel primitives)."""
    penalty_bodies: tuple[str, ...]
    """Bodies whose contact with the terrain is penalised (collision term)."""
    termination_bodies: tuple[str, ...]
    """Bodies whose contact with the terrain ends the episode."""
    soft_limits: tuple[float, float, float]
    """Soft limit fractions for (position, velocity, torque)."""
    only_positive_rewards: bool
    camera: CameraSpec
    commands: CommandSpec
    reward_scales: dict[str, float]
    """Per-term reward scale (Table I of the paper; multiplied by the policy dt)."""
    total_mass: float
    """Fact-sheet total mass [kg]; the MJCF must match within 5 %."""
    terrain: dict[str, Any] = dataclasses.field(default_factory=dict)
    """Optional ``[terrain]`` table: overrides of :class:`viploco.terrain.tiles.TerrainConfig`
    fields for this robot's size, ``proportions`` (a table TYPE = fraction) for the
    curriculum mix, and ``slots_per_foot`` (per-foot terrain slots under feet-only contacts,
    :class:`viploco.env.tile_terrain.TileTerrainConfig`). Validated when the env is built."""

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def mjcf_path(self) -> Path:
        return self.root / self.mjcf

    @property
    def scene_path(self) -> Path:
        return self.root / self.scene

    @property
    def is_position(self) -> np.ndarray:
        """Boolean mask (num_joints,) of position-controlled joints."""
        return np.array([k == "position" for k in self.joint_kinds])

    @property
    def unbounded_joints(self) -> tuple[int, ...]:
        """Indices of the joints without a position range: the velocity-controlled ones
        (wheels; their MJCF hinges are unlimited, ``tests/robots``)."""
        return tuple(int(i) for i in np.flatnonzero(~self.is_position))

    @property
    def camera_pitch_rad(self) -> float:
        return math.radians(self.camera.pitch_deg)


# --------------------------------------------------------------------------
# Loading and validation

_PER_JOINT = ("joint_kinds", "nominal_q", "kp", "kd", "torque_limit", "velocity_limit",
              "action_scale")


def robots_root() -> Path:
    """Folder that holds one sub-folder per robot."""
    here = Path(__file__).resolve()
    packaged = here.parent.parent / "_robots"
    if packaged.is_dir():
        return packaged
    repo = here.parents[3] / "robots"  # src/viploco/robots/spec.py -> repo/robots
    if repo.is_dir():
        return repo
    raise RobotSpecError(
        f"robot models not found: looked in {packaged} and {repo}. Reinstall viploco "
        "(pip install .) or run from a checkout that has the robots/ folder."
    )


def known_robots() -> tuple[str, ...]:
    root = robots_root()
    return tuple(sorted(p.name for p in root.iterdir() if (p / "spec.toml").is_file()))


def _require(table: dict[str, Any], key: str, where: str) -> Any:
    if key not in table:
        raise RobotSpecError(f"{where}: missing field '{key}'")
    return table[key]


def _floats(value: Any, field: str, where: str, length: int | None = None) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    ):
        raise RobotSpecError(f"{where}: field '{field}' must be a list of numbers, got {value!r}")
    if length is not None and len(value) != length:
        raise RobotSpecError(
            f"{where}: field '{field}' has {len(value)} entries but there are {length} joints"
        )
    out = tuple(float(v) for v in value)
    if not all(math.isfinite(v) for v in out):
        raise RobotSpecError(f"{where}: field '{field}' has a non-finite entry")
    return out


def _strings(value: Any, field: str, where: str) -> tuple[str, ...]:
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise RobotSpecError(f"{where}: field '{field}' must be a list of strings, got {value!r}")
    return tuple(value)


def parse_spec(data: dict[str, Any], root: Path, where: str = "spec.toml") -> RobotSpec:
    """Validate a parsed ``spec.toml`` table and build a :class:`RobotSpec`.

    Raises :class:`RobotSpecError` naming the offending field.
    """
    name = _require(data, "name", where)
    if not isinstance(name, str):
        raise RobotSpecError(f"{where}: field 'name' must be a string")
    joints = _require(data, "joints", where)
    if not isinstance(joints, dict):
        raise RobotSpecError(f"{where}: field 'joints' must be a table")
    joint_names = _strings(_require(joints, "names", f"{where} [joints]"), "joints.names", where)
    n = len(joint_names)
    if n == 0:
        raise RobotSpecError(f"{where}: field 'joints.names' is empty")
    kinds = _strings(_require(joints, "kinds", f"{where} [joints]"), "joints.kinds", where)
    if len(kinds) != n:
        raise RobotSpecError(f"{where}: field 'joints.kinds' has {len(kinds)} entries but there are {n} joints")
    for k in kinds:
        if k not in JOINT_KINDS:
            raise RobotSpecError(f"{where}: field 'joints.kinds' has unknown kind {k!r}; use one of {JOINT_KINDS}")
    per_joint = {
        f: _floats(_require(joints, f, f"{where} [joints]"), f"joints.{f}", where, n)
        for f in _PER_JOINT if f != "joint_kinds"
    }
    for f in ("torque_limit", "velocity_limit", "action_scale"):
        if any(v <= 0 for v in per_joint[f]):
            raise RobotSpecError(f"{where}: field 'joints.{f}' must be positive")

    body = _require(data, "body", where)
    cam = _require(data, "camera", where)
    cmd = _require(data, "commands", where)
    contacts = _require(data, "contacts", where)
    rewards = _require(data, "rewards", where)
    if not isinstance(rewards, dict) or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in rewards.values()
    ):
        raise RobotSpecError(f"{where}: field 'rewards' must be a table of numbers")

    soft = _floats(_require(data, "soft_limits", where), "soft_limits", where, None)
    if len(soft) != 3:
        raise RobotSpecError(f"{where}: field 'soft_limits' needs 3 entries (pos, vel, torque)")

    def num(table: dict[str, Any], key: str, w: str) -> float:
        v = _require(table, key, w)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise RobotSpecError(f"{w}: field '{key}' must be a number, got {v!r}")
        return float(v)

    def pair(table: dict[str, Any], key: str, w: str) -> tuple[float, float]:
        v = _floats(_require(table, key, w), key, w, None)
        if len(v) != 2 or v[0] > v[1]:
            raise RobotSpecError(f"{w}: field '{key}' must be [low, high] with low <= high")
        return (v[0], v[1])

    wc, wcmd, wb, wcon = f"{where} [camera]", f"{where} [commands]", f"{where} [body]", f"{where} [contacts]"
    spec = RobotSpec(
        name=name,
        root=root,
        mjcf=str(_require(data, "mjcf", where)),
        scene=str(_require(data, "scene", where)),
        base_body=str(_require(body, "base", wb)),
        imu_site=str(_require(body, "imu_site", wb)),
        camera_site=str(_require(body, "camera_site", wb)),
        joint_names=joint_names,
        joint_kinds=kinds,
        nominal_q=per_joint["nominal_q"],
        kp=per_joint["kp"],
        kd=per_joint["kd"],
        torque_limit=per_joint["torque_limit"],
        velocity_limit=per_joint["velocity_limit"],
        action_scale=per_joint["action_scale"],
        action_clip=num(joints, "action_clip", f"{where} [joints]"),
        nominal_base_height=num(body, "nominal_height", wb),
        spawn_height=num(body, "spawn_height", wb),
        height_norm=num(body, "height_norm", wb),
        total_mass=num(body, "total_mass", wb),
        feet_geoms=_strings(_require(contacts, "feet_geoms", wcon), "contacts.feet_geoms", where),
        penalty_bodies=_strings(_require(contacts, "penalty_bodies", wcon), "contacts.penalty_bodies", where),
        termination_bodies=_strings(
            _require(contacts, "termination_bodies", wcon), "contacts.termination_bodies", where),
        soft_limits=(soft[0], soft[1], soft[2]),
        only_positive_rewards=bool(_require(data, "only_positive_rewards", where)),
        camera=CameraSpec(
            pos=tuple(_floats(_require(cam, "pos", wc), "camera.pos", where, 3)),  # type: ignore[arg-type]
            pitch_deg=num(cam, "pitch_deg", wc),
            pitch_noise_deg=num(cam, "pitch_noise_deg", wc),
            far=num(cam, "far", wc),
        ),
        commands=CommandSpec(
            vx=pair(cmd, "vx", wcmd),
            yaw_rate=pair(cmd, "yaw_rate", wcmd),
            heading_gain=num(cmd, "heading_gain", wcmd) if "heading_gain" in cmd else 0.5,
            resample_s=num(cmd, "resample_s", wcmd) if "resample_s" in cmd else 10.0,
            zero_below=num(cmd, "zero_below", wcmd) if "zero_below" in cmd else 0.2,
        ),
        reward_scales={str(k): float(v) for k, v in rewards.items()},
        terrain=dict(data.get("terrain", {})),
    )
    if not spec.feet_geoms:
        raise RobotSpecError(f"{where}: field 'contacts.feet_geoms' is empty")
    if spec.camera.far <= 0:
        raise RobotSpecError(f"{where}: field 'camera.far' must be positive")
    return spec


def load_spec(name: str) -> RobotSpec:
    """Load ``robots/<name>/spec.toml``.

    Raises :class:`RobotSpecError` listing the known robots if ``name`` is unknown.
    """
    known = known_robots()
    if name not in known:
        raise RobotSpecError(f"unknown robot {name!r}; known robots: {', '.join(known)}")
    root = robots_root() / name
    path = root / "spec.toml"
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise RobotSpecError(f"{path}: not valid TOML ({e}); fix the file") from e
    return parse_spec(data, root, where=str(path))
