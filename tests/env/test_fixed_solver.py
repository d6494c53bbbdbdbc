"""The fixed-length solver loop gives MJX's physics bit for bit, with no data-dependent loop."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from box_drop_helpers import drop, tilted_box
from mujoco import mjx

from viploco.env import fixed_solver
from viploco.env.factory import build_env
from viploco.env.integrator import make_step
from viploco.robots.model import PhysicsConfig

SUBSTEPS = 40  # 0.2 s: the standing envs are in contact, the dropped one is still falling
ITERATIONS = 4  # more than the default 2, and an exit tolerance looser than MuJoCo's 1e-8:
TOLERANCE = 1e-4  # meant to let the exit test, not the trip count, end some envs' solves


def _batch_rollout(env, step):
    """A jitted, vmapped scan of ``step`` over SUBSTEPS physics steps of 3 Go1s on the mixed
    terrain under a PD law towards random targets, with the exit tolerance TOLERANCE; the
    third starts 1 m higher, in free fall without contacts."""
    c = env.c
    sys = env.sys.replace(opt=env.sys.opt.replace(tolerance=TOLERANCE))
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(5), 3))
    d0 = states.data
    d0 = d0.replace(qpos=d0.qpos.at[2, 2].add(1.0))
    noise = 0.3 * jax.random.normal(jax.random.PRNGKey(6), (SUBSTEPS, 3, env.action_size))

    def one(d, u):
        q, qd = d.qpos[c.qpos_joint], d.qvel[c.qvel_joint]
        tau = jnp.clip(c.kp * (c.q0 + u - q) - c.kd * qd, -c.torque_limit, c.torque_limit)
        return step(sys, d.replace(ctrl=tau))

    def run(d):
        return jax.lax.scan(lambda d, u: (jax.vmap(one)(d, u), None), d, noise)[0]

    compiled = jax.jit(run).lower(d0).compile()
    return compiled(d0), compiled.as_text()


def _assert_same(a, b):
    for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(a), jax.tree.leaves(b),
                            strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y),
                                      err_msg=jax.tree_util.keystr(path))


def _while_loops(hlo: str) -> tuple[int, int]:
    """(while loops, those without a trip count XLA could prove) in compiled HLO text."""
    loops = [ln for ln in hlo.splitlines() if re.search(r"\bwhile\(", ln)]
    return len(loops), sum("known_trip_count" not in ln for ln in loops)


def test_batched_fixed_loop_is_bitwise_mjx_loop_and_has_known_trip_counts(monkeypatch):
    """vmapped, as the env runs; the default's 2 iterations are checked unbatched against
    ``mjx.step`` in tests/env/test_integrator.py."""
    assert PhysicsConfig().solver_fixed_trips       # the default
    env_while = build_env("go1", "mixed", physics=PhysicsConfig(
        solver_fixed_trips=False, solver_iterations=ITERATIONS))
    env_fixed = build_env("go1", "mixed", physics=PhysicsConfig(solver_iterations=ITERATIONS))
    a, hlo_while = _batch_rollout(env_while, env_while.physics_step)
    b, hlo_fixed = _batch_rollout(env_fixed, env_fixed.physics_step)
    assert float(jnp.abs(a._impl.efc_force[:2]).max()) > 1.0   # standing envs: contacts
    assert float(jnp.abs(a._impl.efc_force[2]).max()) == 0.0   # the falling one: none
    assert np.isfinite(np.asarray(a.qpos)).all()
    _assert_same(a, b)
    assert _while_loops(hlo_while)[1] == 1          # MJX's solver loop
    loops, unknown = _while_loops(hlo_fixed)
    assert loops > 0 and unknown == 0
    # the comparison sees the trips: a loop that stops every env after its first trip gives
    # other physics (once an env has converged, further trips are exact no-ops here, as the
    # line search then takes a zero step, so keeping MJX's per-env exit is what makes the
    # loop exact in general, not what changes these numbers)
    monkeypatch.setattr(fixed_solver, "_go_on", lambda m, d, ctx: ctx.solver_niter < 1)
    c, _ = _batch_rollout(env_fixed, env_fixed.physics_step)
    assert not np.array_equal(np.asarray(a.qvel), np.asarray(c.qvel))


def test_one_iteration_matches_mjx():
    """One iteration: MJX runs it without the exit test; one env, not batched."""
    phys = {"solver_iterations": 1}
    env_while = build_env("go1", "rough_flat",
                          physics=PhysicsConfig(solver_fixed_trips=False, **phys))
    env_fixed = build_env("go1", "rough_flat", physics=PhysicsConfig(**phys))
    d0 = env_fixed.reset(jax.random.PRNGKey(2)).data

    def run(step):
        sys = env_fixed.sys
        return jax.jit(lambda d: jax.lax.scan(lambda d, _: (step(sys, d), None), d, None,
                                              length=20)[0])(d0)

    _assert_same(run(env_while.physics_step), run(env_fixed.physics_step))


@pytest.mark.parametrize("integrator", ["Euler", "implicitfast", "RK4"])
def test_make_step_keeps_mjx_physics_for_every_integrator(integrator):
    """A tilted box dropped on a plane (corner contacts that take the solver more than one
    iteration), 60 steps: the fixed loop (Euler, implicitfast without the mass-factor reuse)
    or plain ``mjx.step`` (RK4, whose stages call the forward pass again) gives
    ``mjx.step``'s bits. (A loop stopping every contact after one trip fails here.)"""
    m = tilted_box(integrator)
    step = make_step(m, reuse_mass_factor=False, solver_fixed_trips=True)
    assert (step is mjx.step) == (integrator == "RK4")
    a, b = drop(m, step)
    assert float(jnp.abs(a._impl.efc_force).max()) > 0.0   # the box is on the plane
    _assert_same(a, b)
