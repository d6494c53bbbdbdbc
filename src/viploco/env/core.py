"""The locomotion env: pure ``reset(key) -> EnvState`` and ``step(state, action) -> EnvState``.

One :class:`LocomotionEnv` holds the static parts (robot spec, compiled MJX model,
index arrays, configs); its methods are pure functions of their arguments and are
meant to be wrapped in ``jax.vmap`` (one call = one env) and ``jax.jit``.
Auto-reset is built in: when an episode ends, the returned state is already the
first state of the next episode (``done`` tells the learner, and
``metrics['episode/*']`` carry the finished episode's statistics).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from viploco.env import observations as obs_lib
from viploco.env import physics as ph
from viploco.env import proximity
from viploco.env.config import EnvConfig
from viploco.env.integrator import make_step
from viploco.env.randomization import (
    apply_domain,
    between,
    domain_draws,
    domain_from_uniforms,
    draw_uniforms,
)
from viploco.env.rewards import RewardContext, check_scales, compute_reward
from viploco.env.state import EnvInfo, EnvState, Observation
from viploco.env.terrain_hooks import FlatTerrainHooks, TerrainHooks
from viploco.robots.model import build_mj_model, feet_only
from viploco.robots.spec import RobotSpec, load_spec
from viploco.sensing.camera import quat_to_rot

_DEPTH_NOISE_STREAM = 0x0DE9
"""``fold_in`` constant of the depth camera's noise stream (``DepthConfig`` noise fields)."""


@dataclasses.dataclass(frozen=True)
class _Consts:
    """Per-robot constant arrays used inside the jitted functions."""

    q0: jax.Array
    kp: jax.Array
    kd: jax.Array
    torque_limit: jax.Array
    action_scale: jax.Array
    is_pos: jax.Array
    leg_mask: jax.Array
    wheel_mask: jax.Array
    qpos_joint: np.ndarray
    qvel_joint: np.ndarray
    foot_geoms: jax.Array
    foot_owner: jax.Array
    penalty_geoms: jax.Array
    penalty_owner: jax.Array
    term_geoms: jax.Array
    term_owner: jax.Array
    terrain_geoms: jax.Array
    foot_home_offset: jax.Array


def heading_target(y: jax.Array, lookahead: float | None) -> jax.Array | float:
    """Heading [rad] that heading mode steers towards: 0, or with a ``lookahead`` L [m] the
    heading that leads from lateral offset ``y`` [m] back to the centre line y = 0 within L
    (-atan(y / L); ``EnvConfig.centerline_lookahead``)."""
    return 0.0 if lookahead is None else -jnp.arctan2(y, lookahead)


class LocomotionEnv:
    """MJX locomotion env for one robot (see module docstring)."""

    def __init__(self, cfg: EnvConfig, spec: RobotSpec,
                 terrain: TerrainHooks | None = None) -> None:
        self.cfg = cfg
        self.spec = spec
        check_scales(self.spec.reward_scales, self.spec.name)
        self.terrain = terrain if terrain is not None else FlatTerrainHooks()
        physics = cfg.physics
        self.physics = physics
        # Feet-only solver contacts: per-foot terrain slots where the terrain offers them.
        per_foot = self.terrain.slots_per_foot if feet_only(physics) else 0
        self.mj_model, self.index = build_mj_model(
            self.spec, physics, 0 if per_foot else self.terrain.physics_slots, per_foot)
        self.sys = mjx.put_model(self.mj_model, impl="jax")
        self.physics_step = make_step(self.mj_model, physics.reuse_mass_factor,
                                      physics.solver_fixed_trips,
                                      physics.unrolled_cholesky)
        """(sys, data) -> data: one physics step (``mjx.step`` or its exact equivalent)."""
        self._data0 = mjx.make_data(self.sys)
        s, ix = self.spec, self.index
        is_pos = s.is_position
        self.c = _Consts(
            q0=jnp.asarray(s.nominal_q), kp=jnp.asarray(s.kp), kd=jnp.asarray(s.kd),
            torque_limit=jnp.asarray(s.torque_limit), action_scale=jnp.asarray(s.action_scale),
            is_pos=jnp.asarray(is_pos), leg_mask=jnp.asarray(is_pos, jnp.float32),
            wheel_mask=jnp.asarray(~is_pos, jnp.float32),
            qpos_joint=ix.qpos_joint, qvel_joint=ix.qvel_joint,
            foot_geoms=jnp.asarray(ix.foot_geoms), foot_owner=jnp.arange(len(ix.foot_geoms)),
            penalty_geoms=jnp.asarray(ix.penalty_geoms),
            penalty_owner=jnp.asarray(ix.penalty_geom_body),
            term_geoms=jnp.asarray(ix.termination_geoms),
            term_owner=jnp.zeros(len(ix.termination_geoms), jnp.int32),
            terrain_geoms=jnp.asarray(np.concatenate([[ix.floor_geom], ix.terrain_geoms])),
            foot_home_offset=jnp.asarray(ix.foot_home_offset, jnp.float32),
        )
        self.num_feet = len(ix.foot_geoms)
        self.num_penalty = len(s.penalty_bodies)
        # Bodies the solver does not collide get a geometric contact test (env/proximity.py).
        term_owner = np.zeros(len(ix.termination_geoms), np.int64)
        self._pen_probe = (None if physics.collide_penalty_bodies else proximity.build_probe(
            self.mj_model, ix.penalty_geoms, ix.penalty_geom_body, self.num_penalty))
        self._term_probe = (None if physics.collide_termination_bodies else proximity.build_probe(
            self.mj_model, ix.termination_geoms, term_owner, 1))
        self.episode_steps = cfg.episode_steps
        self.push_steps = max(1, int(round(cfg.randomization.push_interval_s / physics.policy_dt)))
        self.resample_steps = max(1, int(round(s.commands.resample_s / physics.policy_dt)))
        self.lag_grace_steps = int(round(cfg.termination.lag_grace_s / physics.policy_dt))

    # ------------------------------------------------------------------ sizes
    @property
    def action_size(self) -> int:
        return self.spec.num_joints

    @property
    def dt(self) -> float:
        return self.physics.policy_dt

    def observation_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shapes of every :class:`Observation` field, derived with ``jax.eval_shape``."""
        st = jax.eval_shape(self.reset, jax.random.PRNGKey(0))
        return {f.name: getattr(st.obs, f.name).shape for f in dataclasses.fields(Observation)}

    # ------------------------------------------------------------------ reset
    def reset(self, key: jax.Array) -> EnvState:
        """First state of an episode (pure; vmap over keys for a batch)."""
        k_terrain, key = jax.random.split(key)
        return self.reset_with_terrain(key, self.terrain.initial(k_terrain))

    def reset_with_terrain(self, key: jax.Array, terrain: Any) -> EnvState:
        """First state of an episode on a given terrain pytree (e.g. a chosen tile type/level)."""
        info, data = self._reset_episode(key, terrain)
        obs = self._observe(data, info, refresh_depth=True)
        info = info.replace(history=obs.history, depth=obs.depth)
        zero = jnp.zeros(())
        return EnvState(data=data, obs=obs, reward=zero, done=jnp.zeros((), bool),
                        terminated=jnp.zeros((), bool), truncated=jnp.zeros((), bool), info=info,
                        metrics=self._zero_metrics())

    def _reset_episode(self, key: jax.Array, terrain: Any) -> tuple[EnvInfo, mjx.Data]:
        """Sample DR, spawn pose and command for a new episode on ``terrain``."""
        cfg, s, c = self.cfg, self.spec, self.c
        r = cfg.randomization
        nj, nf, nb = s.num_joints, self.num_feet, self.mj_model.nbody
        key, k_spawn, k_u = jax.random.split(key, 3)
        u_dom, u_q, u_v, u_cmd, u_pitch = draw_uniforms(
            k_u, domain_draws(nj, nb), c.q0.shape, (6,), (2,), ())
        domain = domain_from_uniforms(u_dom, r, nj, nb, self.index.base_body)
        spawn = self.terrain.spawn(terrain, k_spawn)  # (3,) surface point
        q = c.q0 * between(u_q, *r.reset_joint_scale) if r.enabled else c.q0
        qpos = jnp.asarray(self._data0.qpos)
        qpos = qpos.at[0:3].set(spawn + jnp.array([0.0, 0.0, s.spawn_height]))
        qpos = qpos.at[3:7].set(jnp.array([1.0, 0.0, 0.0, 0.0]))
        qpos = qpos.at[c.qpos_joint].set(q)
        v = r.reset_base_velocity if r.enabled else 0.0
        qvel = jnp.zeros(self.mj_model.nv).at[0:6].set(between(u_v, -v, v))
        data = self._data0.replace(qpos=qpos, qvel=qvel)
        heading_mode = self.terrain.heading_mode(terrain)
        command = self._sample_command(u_cmd, heading_mode)
        pitch_noise = between(u_pitch, -1.0, 1.0)
        pitch = jnp.deg2rad(s.camera.pitch_deg + s.camera.pitch_noise_deg * pitch_noise)
        info = EnvInfo(
            key=key, step=jnp.zeros((), jnp.int32), command=command, heading_mode=heading_mode,
            last_action=jnp.zeros(nj), last_qvel=jnp.zeros(nj), feet_air_time=jnp.zeros(nf),
            last_contact=jnp.zeros(nf, bool),
            history=jnp.zeros((cfg.history_length, obs_lib.proprio_size(nj, nj))),
            domain=domain, origin=spawn, terrain=terrain,
            depth=jnp.zeros(self.terrain.depth_shape), camera_pitch=pitch,
            episode_return=jnp.zeros(()))
        return info, data

    def _sample_command(self, u: jax.Array, heading_mode: jax.Array) -> jax.Array:
        """(3,) command (vx, vy = 0, yaw rate) from ``u``, two U[0, 1) numbers."""
        cs = self.spec.commands
        vx = between(u[0], *cs.vx)
        vx = jnp.where(jnp.abs(vx) <= cs.zero_below, 0.0, vx)
        yaw = between(u[1], *cs.yaw_rate)
        yaw = jnp.where(heading_mode, 0.0, yaw)  # heading mode: computed each step from the heading
        if self.cfg.fixed_command is not None:
            vx = jnp.asarray(self.cfg.fixed_command[0], jnp.float32)
            yaw = jnp.where(heading_mode, 0.0, self.cfg.fixed_command[1])
        return jnp.stack([vx, jnp.zeros(()), yaw])

    # ------------------------------------------------------------------ step
    def step(self, state: EnvState, action: jax.Array,
             refresh_depth: jax.Array | bool = True) -> EnvState:
        """Advance one policy step (decimation physics substeps), with auto-reset.

        ``refresh_depth`` says whether the depth image is re-rendered at this step. Pass
        the SAME unbatched value to every env (``vmap(..., in_axes=(0, 0, None))``) so the
        renderer runs only on refresh steps (every ``model_decimation`` policy steps, 10 Hz);
        between refreshes the image is held. An env reset between two refreshes keeps its
        old image until the next refresh (its internal model restarts there).
        """
        cfg, s, c = self.cfg, self.spec, self.c
        info = state.info
        # the reset candidate's tile and episode get keys of their own (one key split twice
        # would give both the same leading sub-keys)
        key, k_step, k_tile, k_reset = jax.random.split(info.key, 4)
        nsub = self.physics.decimation
        u_motor, u_push, u_cmd, u_lat, u_push_at = draw_uniforms(
            k_step, (nsub, s.num_joints), (2,), (2,), (), ())
        action = jnp.clip(action, -s.action_clip, s.action_clip)

        def pd_target(a: jax.Array) -> jax.Array:
            return jnp.where(c.is_pos, c.q0 + c.action_scale * a, c.action_scale * a)

        target, last_target = pd_target(action), pd_target(info.last_action)
        sys = apply_domain(self.sys, info.domain, self.index.foot_geoms, self.index.base_body)
        sys = self.terrain.apply_physics(sys, info.terrain, state.data.qpos[0:3],
                                         self._feet_now(state), self.index)
        kp = c.kp * info.domain.kp_scale
        kd = c.kd * info.domain.kd_scale
        r = cfg.randomization
        strength = (between(u_motor, *r.motor_strength) if r.enabled
                    else jnp.ones((nsub, s.num_joints)))
        # latency: the first `lag` substeps still apply the previous action's target
        lag = (jnp.minimum(jnp.floor(u_lat * (r.latency_substeps + 1)), r.latency_substeps)
               if r.enabled else jnp.zeros(()))

        def substep(data: mjx.Data, inp: tuple[jax.Array, jax.Array]
                    ) -> tuple[mjx.Data, jax.Array]:
            strength_t, i = inp
            tgt = jnp.where(i < lag, last_target, target)
            q = data.qpos[c.qpos_joint]
            qd = data.qvel[c.qvel_joint]
            tau = jnp.where(c.is_pos, kp * (tgt - q) - kd * qd, kd * (tgt - qd))
            tau = jnp.clip(tau * strength_t, -c.torque_limit, c.torque_limit)
            data = self.physics_step(sys, data.replace(ctrl=tau))
            return data, tau

        data, taus = jax.lax.scan(substep, state.data, (strength, jnp.arange(nsub)))
        tau = taus[-1]

        # --- kinematics and contacts
        qpos, qvel = data.qpos, data.qvel
        rot = quat_to_rot(qpos[3:7])
        lin_vel = rot.T @ qvel[0:3]
        ang_vel = qvel[3:6]
        heading = jnp.arctan2(rot[1, 0], rot[0, 0])
        gravity = rot.T @ jnp.array([0.0, 0.0, -1.0])
        q, qd = qpos[c.qpos_joint], qvel[c.qvel_joint]
        forces = ph.contact_forces_world(data)  # decoded once, shared by the three queries
        foot_f = ph.forces_on(data, forces, c.foot_geoms, c.foot_owner, self.num_feet,
                              c.terrain_geoms)
        pen_contact, term_contact = self._body_contacts(data, forces, info.terrain)
        contact = jnp.linalg.norm(foot_f, axis=-1) > cfg.rewards.contact_threshold
        contact_filt = contact | info.last_contact
        first_contact = (info.feet_air_time > 0) & contact_filt
        air_time = info.feet_air_time + self.dt

        # --- command (heading mode: yaw rate from the heading error to 0, or to the heading
        # that leads back to the centre line y = 0 with cfg.centerline_lookahead)
        cs = s.commands
        step_no = info.step + 1
        resample = (step_no % self.resample_steps) == 0
        command = jnp.where(resample, self._sample_command(u_cmd, info.heading_mode), info.command)
        target = heading_target(qpos[1], cfg.centerline_lookahead)
        yaw_cmd = jnp.clip(cs.heading_gain * ph.wrap_angle(target - heading), cs.yaw_rate[0],
                           cs.yaw_rate[1])
        command = command.at[2].set(jnp.where(info.heading_mode, yaw_cmd, command[2]))

        # --- terminations
        t = cfg.termination
        level = self.terrain.level(info.terrain)
        lagging = ((command[0] > 0) & (lin_vel[0] - command[0] < -t.lag_velocity)) | (
            (command[0] < 0) & (lin_vel[0] - command[0] > t.lag_velocity))
        # steps since the episode began or the command was last resampled (both reset it)
        since_command = step_no % self.resample_steps
        lagging = lagging & (since_command >= self.lag_grace_steps)
        # a blown-up simulation (non-finite qpos, absurd or NaN qvel) ends the episode like a
        # fall; its other reward terms (squared accelerations: ~1e21 per step in a Cassie run)
        # would reach the returns and overflow the value loss
        diverged = ~(jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.abs(qvel) < t.max_speed))
        terminated = (term_contact | (gravity[2] > 0)
                      | (qvel[2] < t.min_vertical_velocity)
                      | (lagging & (level >= t.lag_min_level))
                      | diverged)
        truncated = (step_no >= self.episode_steps) & ~terminated
        done = terminated | truncated

        # --- rewards
        feet_pos = data.geom_xpos[c.foot_geoms]
        ctx = RewardContext(
            command=command, lin_vel=lin_vel, ang_vel=ang_vel, heading=heading, torques=tau,
            qvel=qd, last_qvel=info.last_qvel, q_offset=(q - c.q0) * c.leg_mask, action=action,
            last_action=info.last_action, leg_mask=c.leg_mask, wheel_mask=c.wheel_mask,
            feet_air_time=air_time, first_contact=first_contact, foot_force=foot_f,
            penalty_contact=pen_contact,
            # fact sheet: feet in filtered contact (this step's or the last one's)
            feet_on_edge=self.terrain.feet_on_edge(info.terrain, feet_pos) & contact_filt,
            constraint_active=self.terrain.constraint_active(info.terrain,
                                                             cfg.rewards.constraint_min_level),
            cheat_active=self.terrain.cheat_active(info.terrain),
            terminated=terminated, dt=self.dt)
        reward, terms = compute_reward(ctx, s.reward_scales, cfg.rewards, s.only_positive_rewards)
        # diverged: the termination penalty alone (a fall's, so that provoking a blow-up
        # never pays better than falling); its other terms are zeroed
        fall = terms.get("reward/termination", jnp.zeros(()))
        reward = jnp.where(diverged, fall, jnp.where(jnp.isfinite(reward), reward, 0.0))
        terms = {k: v if k == "reward/termination" else jnp.where(diverged, 0.0, v)
                 for k, v in terms.items()}

        # --- pushes (applied to the next step's initial velocity)
        # a push at each step with probability 1 / push_steps: mean interval push_interval_s
        push = r.enabled & r.pushes & (u_push_at < 1.0 / self.push_steps)
        vxy = between(u_push, -r.push_velocity, r.push_velocity)
        data = data.replace(qvel=data.qvel.at[0:2].set(jnp.where(push, vxy, data.qvel[0:2])))

        info = info.replace(
            key=key, step=step_no, command=command, last_action=action, last_qvel=qd,
            feet_air_time=air_time * ~contact_filt, last_contact=contact,
            episode_return=info.episode_return + reward)
        walked = jnp.where(diverged, 0.0, jnp.linalg.norm(qpos[0:2] - info.origin[0:2]))
        # the curriculum measures from the tile's centre (the tile frame's origin), as the fact
        # sheet and the public code do, not from the noisy spawn: the pass mark (4 m) stays
        # tied to the obstacles, which sit at fixed x in the tile
        from_centre = jnp.where(diverged, 0.0, jnp.linalg.norm(qpos[0:2]))
        metrics = dict(self._zero_metrics())
        metrics.update(terms)
        metrics.update({
            "episode/return": jnp.where(done, info.episode_return, 0.0),
            "episode/length": jnp.where(done, step_no.astype(jnp.float32), 0.0),
            "episode/distance": jnp.where(done, walked, 0.0),
            "episode/done": done.astype(jnp.float32),
            "episode/terminated": terminated.astype(jnp.float32),
            "episode/diverged": diverged.astype(jnp.float32),
        })

        # --- auto-reset: a finished episode continues as a fresh one (curriculum updated).
        # Under vmap a branch would run both sides anyway, so the reset candidate (new tile,
        # DR, spawn, command: array ops only, no forward pass) is built every step and
        # selected per env with `where` (for the physics, only its integration state).
        commanded = jnp.abs(info.command[0]) * cfg.episode_length_s
        next_terrain = self.terrain.next_episode(info.terrain, from_centre, commanded, k_tile)
        r_info, r_data = self._reset_episode(k_reset, next_terrain)
        pick = lambda a, b: jnp.where(done, a, b)
        data = ph.select_state(done, r_data, data)
        info = jax.tree.map(pick, r_info, info)
        zf = lambda x: jnp.where(done, jnp.zeros_like(x), x)
        obs = self._observe(data, info, refresh_depth=refresh_depth, foot_force=zf(foot_f),
                            contact=zf(contact), penalty_contact=zf(pen_contact))
        info = info.replace(history=obs.history, depth=obs.depth)
        return EnvState(data=data, obs=obs, reward=reward, done=done, terminated=terminated,
                        truncated=truncated, info=info, metrics=metrics)

    def _feet_now(self, state: EnvState) -> jax.Array:
        """(nf, 3) world foot positions at the start of a step [m]: the last substep's
        kinematics, or at an episode's first state (simulated time 0: no physics yet, so
        ``geom_xpos`` is stale) the home-pose offsets placed with the base pose. The time, not
        ``info.step``, marks the first state: training may start an episode's step count
        anywhere (``TrainConfig.random_initial_step``)."""
        qpos = state.data.qpos
        home = qpos[0:3] + self.c.foot_home_offset @ quat_to_rot(qpos[3:7]).T
        return jnp.where(state.data.time == 0, home, state.data.geom_xpos[self.c.foot_geoms])

    def _body_contacts(self, data: mjx.Data, forces: jax.Array,
                       terrain: Any) -> tuple[jax.Array, jax.Array]:
        """(npen,) bool penalty-body contacts and () bool termination contact, from contact
        forces (bodies the solver collides) or geometry (``collide_*_bodies`` off)."""
        c, cfg = self.c, self.cfg

        def geometric(probe: proximity.GeomProbe) -> jax.Array:
            pts = proximity.world_points(probe, data.geom_xpos, data.geom_xmat)
            hit = self.terrain.touches(terrain, pts, jnp.asarray(probe.radius)[:, None])
            return proximity.per_owner(probe, jnp.any(hit, axis=-1))

        if not self.num_penalty or not len(self.index.penalty_geoms):
            pen = jnp.zeros(self.num_penalty, bool)
        elif self._pen_probe is not None:
            pen = geometric(self._pen_probe)
        else:
            pen = jnp.linalg.norm(ph.forces_on(data, forces, c.penalty_geoms, c.penalty_owner,
                                               self.num_penalty, c.terrain_geoms),
                                  axis=-1) > cfg.rewards.collision_threshold
        if not len(self.index.termination_geoms):
            term = jnp.zeros((), bool)
        elif self._term_probe is not None:
            term = geometric(self._term_probe)[0]
        else:
            term = jnp.linalg.norm(ph.forces_on(data, forces, c.term_geoms, c.term_owner, 1,
                                                c.terrain_geoms)) > cfg.termination.contact_force
        return pen, term

    # ------------------------------------------------------------------ observations
    def _observe(self, data: mjx.Data, info: EnvInfo, refresh_depth: jax.Array | bool,
                 foot_force: jax.Array | None = None, contact: jax.Array | None = None,
                 penalty_contact: jax.Array | None = None) -> Observation:
        """Observation from qpos/qvel (valid right after a reset, before any forward pass)."""
        cfg, s, c = self.cfg, self.spec, self.c
        nf = self.num_feet
        foot_force = jnp.zeros((nf, 3)) if foot_force is None else foot_force
        contact = jnp.zeros(nf, bool) if contact is None else contact
        penalty_contact = (jnp.zeros(self.num_penalty, bool) if penalty_contact is None
                           else penalty_contact)
        qpos, qvel = data.qpos, data.qvel
        rot = quat_to_rot(qpos[3:7])
        q, qd = qpos[c.qpos_joint], qvel[c.qvel_joint]
        proprio = obs_lib.proprio(
            ang_vel=qvel[3:6], gravity=rot.T @ jnp.array([0.0, 0.0, -1.0]), command=info.command,
            q_offset=(q - c.q0) * c.leg_mask, qd=qd, last_action=info.last_action, cfg=cfg)
        history = jnp.concatenate([info.history[1:], proprio[None]], axis=0)
        privileged = obs_lib.privileged(
            lin_vel=rot.T @ qvel[0:3], foot_force=foot_force, contact=contact,
            penalty_contact=penalty_contact, domain=info.domain,
            base_body=self.index.base_body, cfg=cfg)
        rpy = ph.quat_to_rpy(qpos[3:7])
        com_state = jnp.concatenate([qpos[0:3], rpy, qvel[0:3], qvel[3:6], q, qd])
        yaw = rpy[2]
        scan = self.terrain.scan(info.terrain, qpos[0:3], yaw, s.height_norm)
        # the camera's noise stream: its own derivation of the running key (fold_in, never
        # one of the key's splits that the next step draws from)
        render = lambda: self.terrain.depth(
            info.terrain, qpos[0:3], qpos[3:7], info.camera_pitch, jnp.asarray(s.camera.pos),
            s.camera.far, jax.random.fold_in(info.key, _DEPTH_NOISE_STREAM), info.depth)
        if isinstance(refresh_depth, bool):
            depth = render() if refresh_depth else info.depth
        else:
            depth = jax.lax.cond(refresh_depth, render, lambda: info.depth)
        clip = cfg.obs_clip
        return Observation(proprio=jnp.clip(proprio, -clip, clip),
                           history=jnp.clip(history, -clip, clip),
                           privileged=jnp.clip(privileged, -clip, clip), scan=scan, depth=depth,
                           com_state=com_state)

    def _zero_metrics(self) -> dict[str, jax.Array]:
        names = [f"reward/{k}" for k, v in self.spec.reward_scales.items() if v != 0.0]
        names += ["episode/return", "episode/length", "episode/distance", "episode/done",
                  "episode/terminated", "episode/diverged"]
        return {n: jnp.zeros(()) for n in names}


def make_env(robot: str, cfg: EnvConfig | None = None, **kwargs: Any) -> LocomotionEnv:
    """Flat-ground env for a robot by name: ``make_env("go1")``."""
    return LocomotionEnv(cfg if cfg is not None else EnvConfig(), load_spec(robot), **kwargs)
