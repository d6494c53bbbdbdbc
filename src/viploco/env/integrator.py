"""One physics step: ``mjx.step``, or the same step without its redundant factorisation
and with a fixed-length solver loop (viploco.env.fixed_solver).

MJX's implicitfast integrator (``mujoco.mjx._src.forward.implicit``, mujoco 3.17) factors
M - dt * dF/dqvel with a dense Cholesky after the forward pass, which has already factored M
(``smooth.factor_m``, stored as ``qLD``). When dF/dqvel is zero, which it is for a model with
no joint or tendon damping and no actuator whose force depends on velocity (viploco's robots:
torque motors driven by the env's PD law), the two factorisations take the same matrix and
give the same bits. Per physics step of Go1 that is one of MJX's five 18 x 18 factorisations
(NOTES, session 36: ~6 ms of an H200 training iteration).

:func:`make_step` returns a step that solves with ``qLD`` instead, and returns the same
``mjx.Data`` as ``mjx.step`` (bit for bit on the CPU: tests/env/test_integrator.py; on a GPU
the two programs may round differently around it), or ``mjx.step`` itself when the model is
not of that kind (with the fixed-length solver loop if asked). The check reads the compiled
``MjModel``; the env's domain randomisation (friction, masses, inertias, CoM) and the
terrain's geom moves change none of the fields it reads.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import mujoco
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import forward as _mjx_forward
from mujoco.mjx._src import smooth as _mjx_smooth
from mujoco.mjx._src import support as _mjx_support

from viploco.env import fixed_solver

StepFn = Callable[[mjx.Model, mjx.Data], mjx.Data]


def velocity_derivative_is_zero(m: mujoco.MjModel) -> bool:
    """Whether dF/dqvel that implicitfast integrates is exactly zero for this model: no dof
    or tendon damping, and no affine actuator gain or bias with a velocity term."""
    if np.any(m.dof_damping != 0) or (m.ntendon and np.any(m.tendon_damping != 0)):
        return False
    affine = int(mujoco.mjtBias.mjBIAS_AFFINE)
    if np.any((m.actuator_biastype == affine) & (m.actuator_biasprm[:, 2] != 0)):
        return False
    affine_gain = int(mujoco.mjtGain.mjGAIN_AFFINE)
    return not np.any((m.actuator_gaintype == affine_gain) & (m.actuator_gainprm[:, 2] != 0))


def reuses_mass_factor(m: mujoco.MjModel) -> bool:
    """Whether :func:`make_step` can skip implicitfast's factorisation for this model."""
    return (m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
            and not _mjx_support.is_sparse(m) and velocity_derivative_is_zero(m))


def _step_reusing_mass_factor(forward: StepFn, sys: mjx.Model, d: mjx.Data,
                              solve_mass: Callable = _mjx_smooth.solve_m) -> mjx.Data:
    """``mjx.step`` for an implicitfast model with dF/dqvel = 0: the forward pass, then the
    integrator's acceleration M^-1 (qfrc_smooth + qfrc_constraint) from the forward pass's
    Cholesky factor of M (``solve_mass``: MJX's ``solve_m``, or
    ``fixed_solver.solve_mass``, which factors M again in the same kernel as it solves)."""
    d = forward(sys, d)
    qacc = solve_mass(sys, d, d.qfrc_smooth + d.qfrc_constraint)
    return _mjx_forward._advance(sys, d, d.act_dot, qacc)


def _step_with_forward(forward: StepFn, sys: mjx.Model, d: mjx.Data) -> mjx.Data:
    """``mjx.step`` with another forward pass, for the Euler and implicitfast integrators
    (which, unlike RK4, call the forward pass only once)."""
    d = forward(sys, d)
    if sys.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER:
        return _mjx_forward.euler(sys, d)
    return _mjx_forward.implicit(sys, d)


def make_step(m: mujoco.MjModel, reuse_mass_factor: bool, solver_fixed_trips: bool = False,
              unrolled_cholesky: bool = False) -> StepFn:
    """The physics step for the MJX model put from ``m``: ``mjx.step``, or the same step
    - with ``reuse_mass_factor`` and a model where it is exact (:func:`reuses_mass_factor`),
      without the integrator's second factorisation of M;
    - with ``solver_fixed_trips`` (Euler and implicitfast models), with the constraint solver's
      loop run for a fixed number of trips (viploco.env.fixed_solver), and with
      ``unrolled_cholesky`` also every Cholesky solve of the step (the mass matrix's and
      Newton's) by viploco.env.spd_solve.
    Every form returns the same ``mjx.Data`` (with ``unrolled_cholesky``, up to rounding,
    and without updating ``qLD``)."""
    if unrolled_cholesky and not solver_fixed_trips:
        raise ValueError("make_step: unrolled_cholesky needs solver_fixed_trips (it works "
                         "inside viploco.env.fixed_solver's forward pass)")
    fixed = solver_fixed_trips and m.opt.integrator in (mujoco.mjtIntegrator.mjINT_EULER,
                                                        mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    forward = (functools.partial(fixed_solver.forward, unrolled_cholesky=unrolled_cholesky)
               if fixed else mjx.forward)
    if reuse_mass_factor and reuses_mass_factor(m):
        solve_mass = (fixed_solver.solve_mass if fixed and unrolled_cholesky
                      else _mjx_smooth.solve_m)
        return functools.partial(_step_reusing_mass_factor, forward, solve_mass=solve_mass)
    if fixed:
        return functools.partial(_step_with_forward, forward)
    return mjx.step
