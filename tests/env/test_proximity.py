"""Geometric contact test for bodies the solver does not collide (env/proximity.py)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.env import proximity
from viploco.env.config import EnvConfig, RandomizationConfig
from viploco.env.core import LocomotionEnv
from viploco.robots.model import PhysicsConfig
from viploco.robots.spec import load_spec


@pytest.fixture(scope="module")
def env():
    physics = PhysicsConfig(collide_penalty_bodies=False, collide_termination_bodies=False)
    assert physics == PhysicsConfig(), "feet-only solver contacts are the default"
    cfg = EnvConfig(physics=physics, randomization=RandomizationConfig(enabled=False))
    return LocomotionEnv(cfg, load_spec("go1"))


def test_probe_points_from_the_mjcf(env):
    """Go1 thigh capsule: radius 0.015, fromto z -0.02..-0.19 -> half length 0.085; trunk box:
    26 surface-grid points, radius 0."""
    m, ix = env.mj_model, env.index
    pen = proximity.build_probe(m, ix.penalty_geoms, ix.penalty_geom_body, env.num_penalty)
    thigh = list(ix.penalty_geoms).index(m.geom("FR_thigh_col").id)
    assert pen.radius[thigh] == pytest.approx(0.015)
    np.testing.assert_allclose(sorted(pen.local_points[thigh, :3, 2]), [-0.085, 0.0, 0.085],
                               atol=1e-6)
    term = proximity.build_probe(m, ix.termination_geoms, np.zeros(1, np.int64), 1)
    corners = term.local_points[0]
    assert corners.shape == (26, 3) and term.radius[0] == 0.0
    np.testing.assert_allclose(np.abs(corners).max(0), [0.1881, 0.04675, 0.057], atol=1e-6)


def test_no_collide_env_stands_and_terminates_on_sunk_trunk(env):
    """Collisions of legs/trunk off: standing at the nominal action has no penalty contacts and
    no termination; a trunk placed into the floor (upright, at rest) terminates on the first
    step from the geometric test alone (gravity and velocity checks are not triggered)."""
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    st = jax.jit(jax.vmap(env.reset))(keys)
    qpos = st.data.qpos.at[1, 2].set(0.03)  # env 1: base 3 cm above the floor (trunk half 5.7 cm)
    st = st.replace(data=st.data.replace(qpos=qpos))
    step = jax.vmap(env.step, in_axes=(0, 0, None))

    @jax.jit
    def run(st):
        def body(s, _):
            s = step(s, jnp.zeros((2, env.action_size)), False)
            return s, (s.terminated, s.metrics["reward/collision"])
        return jax.lax.scan(body, st, None, length=100)

    _, (terminated, collision) = run(st)
    terminated, collision = np.asarray(terminated), np.asarray(collision)
    assert terminated[0, 1], "sunk trunk must terminate at once"
    assert not terminated[:, 0].any(), "standing robot must not terminate"
    assert (collision[:, 0] == 0).all(), "standing robot has no penalty-body contacts"


@pytest.mark.slow
def test_geometric_contacts_agree_with_solver_contacts_on_stairs():
    """Random actions on stairs (level 5) with full physics collisions: the geometric test,
    evaluated on the same states, flags every step the contact forces flag (it is
    conservative) and agrees on >= 99 % of (env, step, body) samples."""
    from viploco.env import physics as ph
    from viploco.env.factory import build_env
    from viploco.env.tile_terrain import TileTerrainConfig
    from viploco.terrain.types import TerrainType

    full = PhysicsConfig(collide_penalty_bodies=True, collide_termination_bodies=True)
    env = build_env("go1", "stairs_up", physics=full,
                    tile=TileTerrainConfig(fixed_type=TerrainType.STAIRS_UP, initial_level=5))
    ix, c = env.index, env.c
    pen_p = proximity.build_probe(env.mj_model, ix.penalty_geoms, ix.penalty_geom_body,
                                  env.num_penalty)
    n = 8

    def geometric(data, terrain):
        pts = proximity.world_points(pen_p, data.geom_xpos, data.geom_xmat)
        hit = env.terrain.touches(terrain, pts, jnp.asarray(pen_p.radius)[:, None])
        return proximity.per_owner(pen_p, jnp.any(hit, -1))

    def by_force(data):
        f = ph.contact_forces_world(data)
        fp = ph.forces_on(data, f, c.penalty_geoms, c.penalty_owner, env.num_penalty,
                          c.terrain_geoms)
        return jnp.linalg.norm(fp, axis=-1) > env.cfg.rewards.collision_threshold

    @jax.jit
    def roll(st, key):
        def body(st, k):
            st = jax.vmap(env.step, in_axes=(0, 0, None))(
                st, jax.random.normal(k, (n, env.action_size)), False)
            return st, (jax.vmap(by_force)(st.data), jax.vmap(geometric)(st.data, st.info.terrain))
        return jax.lax.scan(body, st, jax.random.split(key, 150))

    st = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))
    _, (force, geo) = roll(st, jax.random.PRNGKey(1))
    force, geo = np.asarray(force), np.asarray(geo)
    assert force.sum() > 0, "the rollout must produce some leg contacts to compare"
    assert (geo | ~force).all(), "a solver contact the geometric test missed"
    assert (force == geo).mean() >= 0.99
