"""A tilted box dropped on a plane: corner contacts that take MJX's solver more than one
iteration, for comparing a physics step with ``mjx.step`` (tests/env/test_fixed_solver.py,
tests/env/test_spd_solve.py)."""

import jax
import mujoco
from mujoco import mjx

STEPS = 60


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
