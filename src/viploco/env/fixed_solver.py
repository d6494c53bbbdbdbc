"""MJX's forward pass with its constraint solver's loop of a fixed length.

Why: ``mujoco.mjx._src.solver.solve`` (mujoco 3.17) runs the Newton (or CG) iterations in a
``lax.while_loop`` whose exit test depends on the data: the iteration count, and the cost
improvement and gradient against ``opt.tolerance``. XLA:GPU runs a loop whose trip count it
cannot prove by copying the predicate to the host and blocking on it before every trip
(its ``WhileThunk``); a loop with a known trip count runs without those waits. In viploco's
env that is the only such loop: with ``opt.iterations`` 2 there are 3 host waits per physics
step, 12 per Go1 policy step, 300 per training rollout of 25 steps at 4,096 envs, where the
rollout kept an H100 idle ~26 ms of 243 (session 39's profile). Measured with this module
(experiments/results/gpu_2026-12-25_s40/): the env alone on mixed terrain +2.2 % (H100) and
+3.9 % (H200) control steps/s; the training iteration -6 ms on an H200, unchanged on an H100.

What: :func:`solve` makes the same trips as a ``lax.scan`` of exactly ``opt.iterations``
trips, each trip kept only where the solver's own exit test still says "go on". That is what
``vmap`` makes of MJX's loop anyway (a batched loop runs until every env has stopped, and an
env that has stopped keeps its state), so the values are the same, bit for bit on the CPU,
batched or not (tests/env/test_fixed_solver.py). The cost: an env batch whose every member
converges early still pays for the remaining trips (at 4,096 envs the card's busy time per
training iteration was the same with either loop, on an H100 and an H200).

The solver's pieces (context, line search, constraint and gradient updates) are MJX's own;
this module only rebuilds the loop around them, and the forward pass that calls it.

With ``unrolled_cholesky`` (``PhysicsConfig.unrolled_cholesky``, on by default), the forward
pass also does its Cholesky solves another way: the Newton step's Hessian systems (at the
context's creation and in every trip) and the mass matrix's solves (``qacc_smooth``; the
integrator's, viploco.env.integrator) go to :mod:`viploco.env.spd_solve`, and MJX's
``factor_m`` is skipped. The values are the same up to float rounding on a GPU, and bit for bit
on the CPU (where spd_solve is XLA's Cholesky again).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx
from mujoco.mjx._src import collision_driver as _collision
from mujoco.mjx._src import constraint as _constraint
from mujoco.mjx._src import forward as _fwd
from mujoco.mjx._src import math as _math
from mujoco.mjx._src import sensor as _sensor
from mujoco.mjx._src import smooth as _smooth
from mujoco.mjx._src import solver as _solver
from mujoco.mjx._src import support as _support
from mujoco.mjx._src.types import ConeType, DisableBit, SolverType

from viploco.env.spd_solve import spd_solve


def unrolls_hessian_solve(m: mjx.Model) -> bool:
    """Whether :func:`solve` with ``unrolled_hessian`` uses :mod:`viploco.env.spd_solve` for
    this model: Newton's method with pyramidal friction cones (otherwise MJX's solve)."""
    return m.opt.solver == SolverType.NEWTON and m.opt.cone == ConeType.PYRAMIDAL


def _update_gradient(m: mjx.Model, d: mjx.Data, ctx: _solver.Context,
                     unrolled_hessian: bool) -> _solver.Context:
    """MJX's ``_update_gradient``, or (``unrolled_hessian``, where
    :func:`unrolls_hessian_solve`) the same Newton step with the Hessian system solved by
    :func:`viploco.env.spd_solve.spd_solve` instead of ``cho_factor`` / ``cho_solve``."""
    if not (unrolled_hessian and unrolls_hessian_solve(m)):
        return _solver._update_gradient(m, d, ctx)
    grad = ctx.Ma - d.qfrc_smooth - ctx.qfrc_constraint
    h = (d._impl.efc_J.T * d._impl.efc_D * ctx.active) @ d._impl.efc_J
    h = _support.full_m(m, d) + h
    return ctx.replace(grad=grad, Mgrad=spd_solve(h, grad))


def _trip(m: mjx.Model, d: mjx.Data, ctx: _solver.Context,
          unrolled_hessian: bool = False) -> _solver.Context:
    """One solver iteration: line search, constraint and gradient update, new direction."""
    ctx = _solver._linesearch(m, d, ctx)
    prev_grad, prev_mgrad = ctx.grad, ctx.Mgrad
    ctx = _solver._update_constraint(m, d, ctx)
    ctx = _update_gradient(m, d, ctx, unrolled_hessian)
    if m.opt.solver == SolverType.NEWTON:
        search = -ctx.Mgrad
    else:  # conjugate gradient with the Polak-Ribiere coefficient, clamped at 0
        beta = jnp.dot(ctx.grad, ctx.Mgrad - prev_mgrad)
        beta = beta / jnp.maximum(mujoco.mjMINVAL, jnp.dot(prev_grad, prev_mgrad))
        search = -ctx.Mgrad + jnp.maximum(0, beta) * ctx.search
    return ctx.replace(search=search, solver_niter=ctx.solver_niter + 1)


def _go_on(m: mjx.Model, d: mjx.Data, ctx: _solver.Context) -> jax.Array:
    """MJX's exit test, negated: () bool, whether another trip is wanted."""
    improvement = _solver._rescale(m, d, ctx.prev_cost - ctx.cost)
    gradient = _solver._rescale(m, d, _math.norm(ctx.grad))
    done = ctx.solver_niter >= m.opt.iterations
    done |= improvement < m.opt.tolerance
    done |= gradient < m.opt.tolerance
    return ~done


def solve(m: mjx.Model, d: mjx.Data, unrolled_hessian: bool = False) -> mjx.Data:
    """``solver.solve`` with a fixed-length loop (module docstring): the constraint forces
    and accelerations of ``d`` after at most ``opt.iterations`` solver iterations.
    ``unrolled_hessian``: Newton's systems solved by :func:`viploco.env.spd_solve.spd_solve`
    (equal to MJX's up to float rounding)."""
    qacc = d.qacc_smooth
    if not m.opt.disableflags & DisableBit.WARMSTART:
        warm = _solver.Context.create(m, d.replace(qacc=d.qacc_warmstart), grad=False)
        smooth = _solver.Context.create(m, d.replace(qacc=d.qacc_smooth), grad=False)
        qacc = jnp.where(warm.cost < smooth.cost, d.qacc_warmstart, d.qacc_smooth)
    d = d.replace(qacc=qacc)
    ctx = _solver.Context.create(m, d, grad=False)
    ctx = _update_gradient(m, d, ctx, unrolled_hessian)
    ctx = ctx.replace(search=-ctx.Mgrad)  # as Context.create: the preconditioned gradient
    if m.opt.iterations == 1:  # as MJX: one iteration, without the exit test
        ctx = _trip(m, d, ctx, unrolled_hessian)
    else:
        def trip(c: _solver.Context, _: None) -> tuple[_solver.Context, None]:
            go = _go_on(m, d, c)
            new = _trip(m, d, c, unrolled_hessian)
            return jax.tree.map(lambda a, b: jnp.where(go, a, b), new, c), None

        ctx, _ = jax.lax.scan(trip, ctx, None, length=m.opt.iterations)
    return d.tree_replace({"qfrc_constraint": ctx.qfrc_constraint, "qacc": ctx.qacc,
                           "_impl.efc_force": ctx.efc_force})


def solves_mass_unrolled(m: mjx.Model) -> bool:
    """Whether :func:`forward` with ``unrolled_cholesky`` solves with the mass matrix by
    :func:`viploco.env.spd_solve.spd_solve` for this model: a dense M (otherwise MJX's
    sparse factorisation and solves)."""
    return not _support.is_sparse(m)


def solve_mass(m: mjx.Model, d: mjx.Data, x: jax.Array) -> jax.Array:
    """M^-1 x by :func:`viploco.env.spd_solve.spd_solve` on the dense M (no stored factor:
    each call factors M again, in the same kernel)."""
    return spd_solve(_support.full_m(m, d), x)


def _fwd_position_unfactored(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """MJX's ``fwd_position`` (mujoco 3.17) without ``factor_m``: ``qLD`` is left as it was,
    as nothing of :func:`forward`'s step with ``unrolled_cholesky`` reads it."""
    d = _smooth.kinematics(m, d)
    d = _smooth.com_pos(m, d)
    d = _smooth.camlight(m, d)
    d = _smooth.tendon(m, d)
    d = _smooth.crb(m, d)
    d = _smooth.tendon_armature(m, d)
    d = _collision.collision(m, d)
    d = _constraint.make_constraint(m, d)
    return _smooth.transmission(m, d)


def _fwd_acceleration_unfactored(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """MJX's ``fwd_acceleration`` with ``qacc_smooth`` from :func:`solve_mass`."""
    qfrc_applied = d.qfrc_applied + _support.xfrc_accumulate(m, d)
    qfrc_smooth = d.qfrc_passive - d.qfrc_bias + d.qfrc_actuator + qfrc_applied
    return d.replace(qfrc_smooth=qfrc_smooth, qacc_smooth=solve_mass(m, d, qfrc_smooth))


def forward(m: mjx.Model, d: mjx.Data, unrolled_cholesky: bool = False) -> mjx.Data:
    """``mjx.forward`` (JAX implementation) with :func:`solve` as its constraint solver.
    ``unrolled_cholesky``: every n x n Cholesky solve of the pass by
    :func:`viploco.env.spd_solve.spd_solve` (the mass matrix's, where
    :func:`solves_mass_unrolled`, and Newton's, where :func:`unrolls_hessian_solve`): the
    same values up to float rounding; then ``qLD`` is not updated."""
    unfactored = unrolled_cholesky and solves_mass_unrolled(m)
    d = (_fwd_position_unfactored if unfactored else _fwd.fwd_position)(m, d)
    d = _sensor.sensor_pos(m, d)
    d = _fwd.fwd_velocity(m, d)
    d = _sensor.sensor_vel(m, d)
    d = _fwd.fwd_actuation(m, d)
    d = (_fwd_acceleration_unfactored if unfactored else _fwd.fwd_acceleration)(m, d)
    if d._impl.efc_J.size == 0:  # no constraints: nothing to solve
        return d.replace(qacc=d.qacc_smooth)
    d = jax.named_scope("solve_fixed_trips")(solve)(m, d, unrolled_cholesky)
    return _sensor.sensor_acc(m, d)
