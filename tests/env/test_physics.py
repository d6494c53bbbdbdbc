"""Contact forces (viploco.env.physics): the force ON a geom, whichever side of the pair."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from viploco.env import physics as ph

# two 1 kg spheres at rest: one on the floor plane (MJX orders the pair plane-sphere: the
# sphere is geom2) and one on a box (sphere-box: the sphere is geom1)
XML = """<mujoco><option timestep="0.005" cone="pyramidal"/><worldbody>
<geom name="floor" type="plane" size="0 0 .05" contype="1" conaffinity="0"/>
<geom name="box" type="box" size=".2 .2 .1" pos="2 0 0.1" contype="1" conaffinity="0"/>
<body pos="0 0 0.02"><freejoint/>
  <geom type="sphere" size=".02" mass="1" contype="0" conaffinity="1"/></body>
<body pos="2 0 0.22"><freejoint/>
  <geom type="sphere" size=".02" mass="1" contype="0" conaffinity="1"/></body>
</worldbody></mujoco>"""


def test_support_force_on_a_foot_points_up_on_the_floor_and_on_a_box():
    m = mujoco.MjModel.from_xml_string(XML)
    sys = mjx.put_model(m, impl="jax")
    step = jax.jit(lambda d: mjx.step(sys, d))
    d = mjx.make_data(sys)
    for _ in range(100):
        d = step(d)
    c = d._impl.contact
    pairs = {(int(a), int(b)) for a, b, dist in zip(c.geom1, c.geom2, c.dist) if dist < 1e-3}
    assert pairs == {(0, 2), (3, 1)}                     # the two orders this test is about
    f = ph.contact_forces_world(d)
    on = ph.forces_on(d, f, jnp.array([2, 3]), jnp.array([0, 1]), 2, jnp.array([0, 1]))
    weight = 9.81 * 1.0
    np.testing.assert_allclose(np.asarray(on)[:, 2], [weight, weight], rtol=0.02)
    np.testing.assert_allclose(np.asarray(on)[:, :2], 0.0, atol=1e-3)
