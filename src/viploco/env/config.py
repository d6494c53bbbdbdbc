"""Env configuration: one frozen dataclass per component, composed in :class:`EnvConfig`.

Per-robot numbers (gains, limits, command ranges, reward scales) live in the
robot spec (``robots/<name>/spec.toml``); these configs hold what is the same
for every robot (fact sheet section B) and the switches an experiment flips.
"""

from __future__ import annotations

import dataclasses

from viploco.robots.model import PhysicsConfig


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Shape parameters of the reward terms (scales come from the robot spec)."""

    tracking_sigma: float = 0.15
    """Tracking kernel exp(-err^2 / sigma) [(m/s)^2]."""
    tracking_clip_margin: float = 0.1
    """Velocity above cmd + margin is not rewarded (paper's clipped tracking) [m/s]."""
    air_time_target: float = 0.5
    """feet_air_time rewards (t_air - target) at touchdown [s]."""
    air_time_min_command: float = 0.1
    """feet_air_time is zero when ||cmd_xy|| <= this [m/s]."""
    contact_threshold: float = 1.0
    """Normal force above which a foot counts as in contact [N]."""
    collision_threshold: float = 0.1
    """Contact force above which a penalty body counts as colliding [N]."""
    stumble_ratio: float = 4.0
    """feet_stumble fires when ||F_xy|| > ratio * |F_z|."""
    cheat_heading: float = 1.0
    """cheat fires when |heading| exceeds this [rad] (all terrains but flat)."""
    stuck_speed: float = 0.1
    """stuck fires when |v_x| < this [m/s] ..."""
    stuck_command: float = 0.1
    """... while |cmd_x| > this [m/s]."""
    constraint_min_level: int = 4
    """feet_edge and feet_stumble are active from this level on (sheet: level > 3)."""


@dataclasses.dataclass(frozen=True)
class RandomizationConfig:
    """Domain randomisation ranges (fact sheet section B)."""

    enabled: bool = True
    friction: tuple[float, float] = (0.5, 2.0)
    """Foot friction coefficient range."""
    added_base_mass: tuple[float, float] = (0.0, 3.0)
    """Mass added to the base [kg]."""
    com_shift: float = 0.05
    """Base CoM shift, uniform in ±this per axis [m]."""
    link_mass_scale: tuple[float, float] = (0.8, 1.2)
    """Scale of the other links' masses."""
    kp_scale: tuple[float, float] = (0.8, 1.2)
    kd_scale: tuple[float, float] = (0.8, 1.2)
    motor_strength: tuple[float, float] = (0.8, 1.2)
    """Torque scale, redrawn every physics substep per joint."""
    pushes: bool = True
    """Random pushes on (with ``enabled``); False: none, the rest of the randomisation kept
    (``viploco-eval --no-pushes``)."""
    push_interval_s: float = 15.0
    """Mean time between pushes, which set the base xy velocity to U(±push_velocity) [s].
    A push comes at each policy step with probability dt / this (memoryless): episodes
    shorter than 15 s are pushed too, as by the reference's global 15 s clock, which an
    episode-step clock (a push only at each episode's 15th second) would never do."""
    push_velocity: float = 1.0
    """[m/s]"""
    reset_joint_scale: tuple[float, float] = (0.5, 1.5)
    """q = q0 * U(range) at reset."""
    reset_base_velocity: float = 0.5
    """Base velocity U(±this) on all 6 axes at reset [m/s, rad/s]."""
    latency_substeps: int = 1
    """Action latency: each policy step, the previous action's PD target stays applied
    for the first U{0, ..., this} physics substeps (fact sheet: 0 or 1 substep, 5 ms)."""

    def __post_init__(self) -> None:
        if self.push_interval_s <= 0:
            raise ValueError("RandomizationConfig.push_interval_s must be > 0 [s]")
        if not isinstance(self.latency_substeps, int) or self.latency_substeps < 0:
            raise ValueError("RandomizationConfig.latency_substeps must be an int >= 0")


@dataclasses.dataclass(frozen=True)
class TerminationConfig:
    """Episode ends (fact sheet section B)."""

    contact_force: float = 1.0
    """Termination-body contact force above which the episode ends [N]."""
    min_vertical_velocity: float = -3.0
    """World v_z below this ends the episode [m/s]."""
    lag_velocity: float = 1.5
    """At level > 3, v_x lagging the command by more than this ends the episode [m/s]."""
    lag_min_level: int = 4
    lag_grace_s: float = 1.0
    """No lag termination in the first this-many seconds after a reset or a command resample
    [s]: the robot starts near rest, and Cassie's commands reach 2.8 m/s, so without it any
    command above ~2 m/s ended an episode on its first step. The fact sheet's rule has no
    grace; 0 reproduces it."""
    max_speed: float = 1000.0
    """Any generalised velocity (base m/s and rad/s, joint rad/s) above this in magnitude, or
    a non-finite state, means the physics diverged (MJX has no MuJoCo-style bad-qacc reset):
    the episode ends as a fall (that step's reward is the termination penalty alone) and the
    curriculum credits no distance. Far above any real motion of the three robots (joint
    limits 15-40 rad/s) and far below the magnitudes at which float32 rewards overflow."""


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Everything the env needs besides the robot spec (the robot is chosen by name where
    the env is built: :func:`viploco.env.factory.build_env`)."""

    physics: PhysicsConfig = PhysicsConfig()
    rewards: RewardConfig = RewardConfig()
    randomization: RandomizationConfig = RandomizationConfig()
    termination: TerminationConfig = TerminationConfig()
    episode_length_s: float = 20.0
    """Timeout [s] (1000 policy steps at 50 Hz)."""
    history_length: int = 5
    """Proprioception history steps for the actor."""
    model_decimation: int = 5
    """Policy steps per internal-model step (depth refresh at 50 / 5 = 10 Hz)."""
    fixed_command: tuple[float, float] | None = None
    """(vx [m/s], yaw rate [rad/s]) used instead of sampled commands (evaluation uses vx 0.6);
    on heading-mode tiles the yaw rate still steers towards the heading target (heading 0,
    or the centre line with ``centerline_lookahead``)."""
    centerline_lookahead: float | None = None
    """None (the fact sheet): heading mode steers the yaw rate towards heading 0. A length L
    [m]: towards the tile's centre line y = 0 instead, target heading -atan(y / L) from the
    base's lateral offset y, so a robot that has drifted sideways is steered back (the tilt
    slot leaves Go1 +-1.8 cm). Off by default; not in the paper."""
    ang_vel_scale: float = 0.25
    dof_vel_scale: float = 0.05
    contact_force_scale: float = 0.005
    com_shift_scale: float = 20.0
    gain_scale: float = 5.0
    obs_clip: float = 100.0

    def __post_init__(self) -> None:
        if self.history_length < 1:
            raise ValueError("EnvConfig.history_length must be >= 1")
        if self.model_decimation < 1:
            raise ValueError("EnvConfig.model_decimation must be >= 1")
        if self.episode_length_s <= 0:
            raise ValueError("EnvConfig.episode_length_s must be > 0")
        if self.termination.lag_grace_s < 0:
            raise ValueError("EnvConfig.termination.lag_grace_s must be >= 0 [s]")
        if self.centerline_lookahead is not None and not self.centerline_lookahead > 0:
            raise ValueError("EnvConfig.centerline_lookahead must be > 0 [m] or None, got "
                             f"{self.centerline_lookahead!r}")

    @property
    def episode_steps(self) -> int:
        return int(round(self.episode_length_s / self.physics.policy_dt))
