"""Per-foot terrain slots (feet-only solver contacts): model layout, box choice, env wiring.

With only the feet colliding in the solver, each foot gets ``slots_per_foot`` terrain slots
that collide with that foot alone, filled with the boxes nearest it. Checked here: the
collision bits (MuJoCo's own pair filter, so the MJX candidate set is nf x (1 + P)), the
nearest-box choice on hand-placed boxes, what ``apply_physics`` writes, the episode-start foot
positions, and that full solver contacts keep the shared window.
"""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from viploco.env.config import EnvConfig, RandomizationConfig
from viploco.env.factory import build_env
from viploco.env.tile_terrain import TileTerrainConfig, nearest_boxes_3d
from viploco.robots.model import FOOT_SLOT_BIT0, PhysicsConfig, build_mj_model
from viploco.robots.spec import RobotSpecError, load_spec
from viploco.terrain.tiles import Terrain, TerrainConfig, generate
from viploco.terrain.types import TerrainType

FULL = PhysicsConfig(collide_penalty_bodies=True, collide_termination_bodies=True)


def _pairs(m: mujoco.MjModel, geoms_a, geoms_b) -> set[tuple[int, int]]:
    """(a, b) pairs that MuJoCo's contype/conaffinity filter lets collide."""
    out = set()
    for a in geoms_a:
        for b in geoms_b:
            if (m.geom_contype[a] & m.geom_conaffinity[b]) or (
                    m.geom_contype[b] & m.geom_conaffinity[a]):
                out.add((int(a), int(b)))
    return out


def test_per_foot_slots_collide_with_their_foot_only():
    spec = load_spec("go1")
    m, ix = build_mj_model(spec, PhysicsConfig(), slots_per_foot=2)
    assert list(ix.terrain_slot_foot) == [0, 0, 1, 1, 2, 2, 3, 3]
    body_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    want = {(int(ix.foot_geoms[f]), int(g)) for g, f in zip(ix.terrain_geoms, ix.terrain_slot_foot)}
    assert _pairs(m, body_geoms, ix.terrain_geoms) == want
    # Every foot still touches the floor; nothing else does (feet-only).
    assert _pairs(m, body_geoms, [ix.floor_geom]) == {(int(f), ix.floor_geom)
                                                      for f in ix.foot_geoms}
    assert m.geom_contype[ix.terrain_geoms[2]] == FOOT_SLOT_BIT0 << 1


def test_mjx_candidate_contacts_count():
    """MJX allocates one contact per sphere-box / sphere-plane candidate: 4 x (1 + 3) = 16 for
    Go1 with the default 3 per-foot slots, against 4 x (1 + 6) = 28 with the shared window."""
    per_foot = build_env("go1", "stairs_up")
    assert list(per_foot.index.terrain_slot_foot) == [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3]
    window = build_env("go1", "stairs_up", tile=TileTerrainConfig(slots_per_foot=0))
    assert per_foot._data0._impl.contact.geom1.shape == (16,)
    assert window._data0._impl.contact.geom1.shape == (28,)
    assert len(window.index.terrain_geoms) == 6 and np.all(window.index.terrain_slot_foot == -1)


def test_full_contacts_keep_the_shared_window():
    env = build_env("go1", "stairs_up", physics=FULL)
    assert len(env.index.terrain_geoms) == 6
    assert np.all(env.index.terrain_slot_foot == -1)
    with pytest.raises(ValueError, match="feet-only"):
        build_mj_model(load_spec("go1"), FULL, slots_per_foot=2)
    with pytest.raises(ValueError, match="not both"):
        build_mj_model(load_spec("go1"), PhysicsConfig(), terrain_slots=6, slots_per_foot=2)
    with pytest.raises(ValueError, match="slots_per_foot"):
        TileTerrainConfig(slots_per_foot=-1)


def _three_boxes() -> Terrain:
    """A flat tile's pytree with three unit-rotation boxes put by hand (others inactive)."""
    t = generate(int(TerrainType.FLAT), 0, jax.random.PRNGKey(0), TerrainConfig())
    n = t.box_center.shape[0]
    center = jnp.zeros((n, 3)).at[:, 2].set(-100.0)
    center = center.at[0].set(jnp.array([0.0, 0.0, 0.0]))
    center = center.at[1].set(jnp.array([1.0, 0.0, 0.0]))
    center = center.at[2].set(jnp.array([0.0, 0.0, 1.0]))
    half = jnp.full((n, 3), 0.01).at[:3].set(0.25)
    active = jnp.zeros(n, bool).at[:3].set(True)
    return t.replace(box_center=center, box_half=half, box_active=active,
                     box_rot=jnp.broadcast_to(jnp.eye(3), (n, 3, 3)),
                     box_quat=jnp.broadcast_to(jnp.array([1.0, 0, 0, 0]), (n, 4)))


def test_nearest_boxes_3d_hand_placed():
    t = _three_boxes()
    pts = jnp.array([[0.0, 0.0, 0.3],    # on top of box 0: box 0 (0.05), box 2 (0.45) ...
                     [0.8, 0.0, 0.3],    # between: box 1 (0.05 up), box 0 (0.55 across) ...
                     [0.0, 0.0, 0.7]])   # nearer box 2 (0.05 below it) than box 0 (0.45)
    idx = np.asarray(nearest_boxes_3d(t, pts, 2))
    assert idx.tolist() == [[0, 2], [1, 0], [2, 0]]


def test_box_distance_hand_placed():
    from viploco.terrain.queries import box_distance

    t = _three_boxes()
    d = np.asarray(box_distance(t, jnp.array([[0.0, 0.0, 0.3], [0.1, 0.0, 0.0]])))
    np.testing.assert_allclose(d[0, :3], [0.05, np.hypot(0.75, 0.05), 0.45], atol=1e-6)
    np.testing.assert_allclose(d[1, :3], [0.0, 0.65, 0.75], atol=1e-6)  # inside box 0
    assert np.all(np.isinf(d[:, 3:]))                                   # inactive boxes


def test_apply_physics_writes_each_foots_nearest_boxes():
    env = build_env("go1", "stairs_up", tile=TileTerrainConfig(slots_per_foot=2))
    t = _three_boxes()
    feet = jnp.array([[0.0, 0.0, 0.3], [0.8, 0.0, 0.3], [0.0, 0.0, 0.7], [1.0, 0.0, 0.3]])
    sys = env.terrain.apply_physics(env.sys, t, jnp.zeros(3), feet, env.index)
    got = np.asarray(sys.geom_pos[env.index.terrain_geoms])
    want = np.asarray(t.box_center)[[0, 2, 1, 0, 2, 0, 1, 0]]
    np.testing.assert_allclose(got, want)


def test_episode_start_feet_are_the_home_pose_feet():
    """At an episode's first state (simulated time 0) ``geom_xpos`` is stale (no physics
    yet); the env places the home-pose foot offsets with the base pose. With DR off (q = q0 =
    home), that is exact kinematics. Later states use the last substep's ``geom_xpos``. The
    time marks the first state, not the step count, which training starts at random steps."""
    cfg = EnvConfig(randomization=RandomizationConfig(enabled=False))
    env = build_env("go1", "stairs_up", cfg=cfg)
    s = jax.jit(env.reset)(jax.random.PRNGKey(3))
    feet_now = jax.jit(env._feet_now)
    m, d = env.mj_model, mujoco.MjData(env.mj_model)
    d.qpos[:] = np.asarray(s.data.qpos)
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(np.asarray(feet_now(s)), d.geom_xpos[env.index.foot_geoms],
                               atol=1e-5)
    fake = jnp.arange(m.ngeom * 3, dtype=jnp.float32).reshape(m.ngeom, 3)
    random_start = s.replace(data=s.data.replace(geom_xpos=fake),
                             info=s.info.replace(step=jnp.int32(7)))
    np.testing.assert_allclose(np.asarray(feet_now(random_start)),
                               d.geom_xpos[env.index.foot_geoms], atol=1e-5)
    later = random_start.replace(data=random_start.data.replace(time=jnp.float32(0.14)))
    np.testing.assert_array_equal(np.asarray(feet_now(later)),
                                  np.asarray(fake[env.index.foot_geoms]))


def test_per_foot_slots_step_like_the_shared_window():
    """From the same states (random actions on stairs, level 5), one env step with per-foot
    slots and one with the shared 6-box window give the same next state: the solver sees the
    same active contacts; only the inactive candidates and the float summation order differ."""
    window = build_env("go1", "stairs_up", level=5, tile=TileTerrainConfig(slots_per_foot=0))
    per_foot = build_env("go1", "stairs_up", level=5)
    B = 4
    step_w = jax.jit(jax.vmap(window.step, in_axes=(0, 0, None)), static_argnums=2)
    step_p = jax.jit(jax.vmap(per_foot.step, in_axes=(0, 0, None)), static_argnums=2)
    s = jax.jit(jax.vmap(window.reset))(jax.random.split(jax.random.PRNGKey(0), B))
    data0 = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), per_foot._data0)
    key = jax.random.PRNGKey(1)
    checked = 0
    for t in range(24):
        key, k = jax.random.split(key)
        a = 0.3 * jax.random.normal(k, (B, window.action_size))
        if t % 8 == 7:  # the same state in the per-foot model's data layout (fewer contacts)
            d = s.data  # geom ids differ (world-body slots come first): copy the feet
            feet = data0.geom_xpos.at[:, per_foot.index.foot_geoms].set(
                d.geom_xpos[:, window.index.foot_geoms])
            sp = s.replace(data=data0.replace(qpos=d.qpos, qvel=d.qvel, time=d.time,
                                              qacc_warmstart=d.qacc_warmstart,
                                              geom_xpos=feet))
            nw, npf = step_w(s, a, False), step_p(sp, a, False)
            np.testing.assert_allclose(np.asarray(npf.data.qpos), np.asarray(nw.data.qpos),
                                       atol=1e-4)
            np.testing.assert_array_equal(np.asarray(npf.done), np.asarray(nw.done))
            checked += 1
        s = step_w(s, a, False)
    assert checked == 3


def test_robot_using_reserved_collision_bits_is_refused(tmp_path):
    spec = load_spec("go1")
    xml = spec.mjcf_path.read_text().replace('conaffinity="1"', 'conaffinity="9"')
    (tmp_path / spec.mjcf).write_text(xml)
    for f in spec.root.iterdir():  # meshes/includes the MJCF may reference
        if f.name != spec.mjcf and not (tmp_path / f.name).exists() and f.is_file():
            (tmp_path / f.name).write_bytes(f.read_bytes())
    bad = dataclasses.replace(spec, root=tmp_path)
    build_mj_model(bad, PhysicsConfig(), terrain_slots=6)  # the shared window does not care
    with pytest.raises(RobotSpecError, match="collision bits"):
        build_mj_model(bad, PhysicsConfig(), slots_per_foot=3)


def test_slots_per_foot_from_the_robot_spec_unless_the_config_says():
    """Cassie's spec asks for 4 per foot (its capsule toes cover more cells of a discrete
    tile); an explicit TileTerrainConfig value wins over the spec; Go1 has no entry: 3."""
    from viploco.env.tile_terrain import DEFAULT_SLOTS_PER_FOOT

    assert list(build_env("cassie", "stairs_up").index.terrain_slot_foot) == [0] * 4 + [1] * 4
    own = build_env("cassie", "stairs_up", tile=TileTerrainConfig(slots_per_foot=2))
    assert list(own.index.terrain_slot_foot) == [0, 0, 1, 1]
    go1 = build_env("go1", "stairs_up")
    assert (go1.index.terrain_slot_foot == 0).sum() == DEFAULT_SLOTS_PER_FOOT == 3


def test_bad_slots_per_foot_in_spec_names_the_field():
    from viploco.env.factory import robot_tile_config

    bad = dataclasses.replace(load_spec("go1"), terrain={"slots_per_foot": -1})
    with pytest.raises(RobotSpecError, match="slots_per_foot"):
        robot_tile_config(bad)
