"""Physics rollouts for comparing a physics step with MJX's (tests/env/test_fixed_solver.py,
tests/env/test_spd_solve.py): a tilted box dropped on a plane, whose corner contacts take
MJX's solver more than one iteration, and a batch of Go1s on the mixed terrain."""

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

STEPS = 60
SUBSTEPS = 40  # 0.2 s: the standing Go1s are in contact, the dropped one is still falling


def tilted_box(integrator: str = "implicitfast") -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(f"""
<mujoco><option integrator="{integrator}" iterations="3"/><worldbody>
  <geom type="plane" size="1 1 0.1"/>
  <body pos="0 0 0.08" euler="20 10 0"><freejoint/><geom type="box" size="0.05 0.04 0.03"/>
  </body>
</worldbody></mujoco>""")


def drop(m: mujoco.MjModel, step) -> tuple[mjx.Data, mjx.Data]:
    """The box's state after STEPS steps of ``mjx.step`` and of ``step``, from rest."""
    sys = mjx.put_model(m, impl="jax")
    d0 = mjx.make_data(sys)

    def run(f):
        return jax.jit(lambda d: jax.lax.scan(lambda d, _: (f(sys, d), None), d, None,
                                              length=STEPS)[0])(d0)

    return run(mjx.step), run(step)


def batch_rollout(env, step, tolerance: float | None = None):
    """A jitted, vmapped scan of ``step`` over SUBSTEPS physics steps of 3 Go1s of ``env`` (a
    LocomotionEnv) under a PD law towards random targets, with the solver's exit tolerance
    ``tolerance`` (None: the model's); the third starts 1 m higher, in free fall without
    contacts. Returns the final mjx.Data and the compiled program's HLO text."""
    c = env.c
    sys = env.sys if tolerance is None else env.sys.replace(
        opt=env.sys.opt.replace(tolerance=tolerance))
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
