"""Env throughput: the full env step vs a bare physics loop of the same model.

Both run ``steps`` policy steps inside one jitted ``lax.scan`` over a vmapped batch.
The bare loop applies the same PD law towards the nominal pose (a few flops) so that
the robot stands and the contact set matches the full env's; it has no observations,
rewards, randomisation, terrain streaming, depth or auto-reset.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from viploco.bench.common import device_name, time_call
from viploco.env.core import LocomotionEnv


def full_env_rollout(env: LocomotionEnv, steps: int, action_scale: float):
    """jitted (state, key) -> state running ``steps`` env steps with random actions."""
    depth_every = env.cfg.model_decimation

    @jax.jit
    def run(state, key):
        def body(s, inp):
            t, k = inp
            a = action_scale * jax.random.uniform(k, (s.done.shape[0], env.action_size),
                                                  minval=-1.0, maxval=1.0)
            s = jax.vmap(env.step, in_axes=(0, 0, None))(s, a, (t % depth_every) == 0)
            return s, None
        keys = jax.random.split(key, steps)
        s, _ = jax.lax.scan(body, state, (jnp.arange(steps), keys))
        return s
    return run


def bare_physics_rollout(env: LocomotionEnv, steps: int):
    """jitted data -> data running ``steps * decimation`` bare physics steps per env (the
    env's own step function: ``mjx.step`` or its equivalent, viploco.env.integrator)."""
    c, sys, physics_step = env.c, env.sys, env.physics_step
    n_sub = env.physics.decimation

    def one_env(d):
        def sub(d, _):
            q, qd = d.qpos[c.qpos_joint], d.qvel[c.qvel_joint]
            tau = jnp.clip(c.kp * (c.q0 - q) - c.kd * qd, -c.torque_limit, c.torque_limit)
            return physics_step(sys, d.replace(ctrl=tau)), None
        d, _ = jax.lax.scan(sub, d, None, length=steps * n_sub)
        return d

    return jax.jit(jax.vmap(one_env))


def bench_env(env: LocomotionEnv, envs: int, steps: int, repeats: int, terrain: str,
              action_scale: float = 0.5, seed: int = 0, bare: bool = True,
              bare_env: LocomotionEnv | None = None) -> dict[str, Any]:
    """Time the full env and (``bare``) a bare physics loop of ``bare_env`` (default: the
    same env's model; for tile terrains the CLI passes the robot's flat-floor env, so the
    ratio is terrain env over bare flat physics, as the terrain issue asks)."""
    reset = jax.jit(jax.vmap(env.reset))
    state = reset(jax.random.split(jax.random.PRNGKey(seed), envs))
    full = full_env_rollout(env, steps, action_scale)
    holder = {"s": state}

    def run_full():
        holder["s"] = full(holder["s"], jax.random.PRNGKey(1))
        return holder["s"].reward

    compile_full, t_full = time_call(run_full, repeats)
    full_sps = envs * steps / t_full
    bare_sps, compile_bare = float("nan"), float("nan")
    if bare:
        benv = bare_env if bare_env is not None else env
        bare_fn = bare_physics_rollout(benv, steps)
        b_state = state if benv is env else jax.jit(jax.vmap(benv.reset))(
            jax.random.split(jax.random.PRNGKey(seed), envs))
        dholder = {"d": b_state.data}

        def run_bare():
            dholder["d"] = bare_fn(dholder["d"])
            return dholder["d"].qpos

        compile_bare, t_bare = time_call(run_bare, repeats)
        bare_sps = envs * steps / t_bare
    return {
        "device": device_name(), "robot": env.spec.name, "envs": envs, "terrain": terrain,
        "control_steps_per_s": full_sps, "physics_control_steps_per_s": bare_sps,
        "ratio": full_sps / bare_sps, "steps_per_call": steps,
        "terrain_slots": len(env.index.terrain_geoms),
        "slots_per_foot": int((env.index.terrain_slot_foot == 0).sum()),  # 0: shared window
        "bare_terrain": "flat" if bare_env is not None else terrain,
        "collide_penalty_bodies": env.physics.collide_penalty_bodies,
        "solver_iterations": env.physics.solver_iterations,
        "compile_s_full": compile_full, "compile_s_bare": compile_bare,
        "nan_free": bool(jnp.all(jnp.isfinite(holder["s"].data.qpos))),
    }
