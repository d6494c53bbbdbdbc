"""The fixed-length solver loop gives MJX's physics bit for bit, with no data-dependent loop."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx
from physics_helpers import batch_rollout, drop, tilted_box

from viploco.env import fixed_solver
from viploco.env.factory import build_env
from viploco.env.integrator import make_step
from viploco.robots.model import PhysicsConfig

ITERATIONS = 4  # more than the default 2, and an exit tolerance looser than MuJoCo's 1e-8:
TOLERANCE = 1e-4  # meant to let the exit test, not the trip count, end some envs' solves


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
        solver_fixed_trips=False, unrolled_cholesky=False, solver_iterations=ITERATIONS))
    env_fixed = build_env("go1", "mixed", physics=PhysicsConfig(
        unrolled_cholesky=False, solver_iterations=ITERATIONS))   # MJX's solves: qLD kept
    a, hlo_while = batch_rollout(env_while, env_while.physics_step, TOLERANCE)
    b, hlo_fixed = batch_rollout(env_fixed, env_fixed.physics_step, TOLERANCE)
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
    c, _ = batch_rollout(env_fixed, env_fixed.physics_step, TOLERANCE)
    assert not np.array_equal(np.asarray(a.qvel), np.asarray(c.qvel))


def test_one_iteration_matches_mjx():
    """One iteration: MJX runs it without the exit test; one env, not batched."""
    phys = {"solver_iterations": 1}
    env_while = build_env("go1", "rough_flat",
                          physics=PhysicsConfig(solver_fixed_trips=False,
                                                unrolled_cholesky=False, **phys))
    env_fixed = build_env("go1", "rough_flat",
                          physics=PhysicsConfig(unrolled_cholesky=False, **phys))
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
