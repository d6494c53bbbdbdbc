"""Depth ray caster against hand-computed geometry."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.sensing.camera import camera_pose, pitch_down_rot
from viploco.sensing.depth import (
    DepthConfig,
    apply_noise,
    normalize_depth,
    ray_directions,
    render_depth,
)
from viploco.terrain import queries, tiles
from viploco.terrain.tiles import generate, quadruped_terrain
from viploco.terrain.types import TerrainType

CFG = DepthConfig(far=4.0)
NB = 4
IDENTITY = jnp.array([1.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def render():
    return jax.jit(render_depth, static_argnums=3)


@pytest.fixture(scope="module")
def make_tile():
    return jax.jit(lambda c, h, gz: tiles.from_boxes(c, h, gz, num_boxes=NB))


@pytest.fixture(scope="module")
def flat(make_tile):
    """Ground plane at z = 0 and no boxes (all NB slots parked)."""
    parked = jnp.array([[0.0, 0.0, tiles.PARKED_Z]])
    t = make_tile(parked, jnp.full((1, 3), tiles.PARKED_HALF), 0.0)
    return t.replace(box_active=jnp.zeros((NB,), bool))


def _pose(base_pos, pitch=0.0, roll=0.0, yaw=0.0):
    """Camera at base_pos (zero mount) with the base rotated by yaw, roll and pitch."""
    def q(axis, a):
        v = [0.0, 0.0, 0.0]
        v[axis] = math.sin(a / 2)
        return jnp.array([math.cos(a / 2), *v])

    def mul(a, b):
        w1, x1, y1, z1 = a
        w2, x2, y2, z2 = b
        return jnp.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                          w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                          w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                          w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])

    quat = mul(q(2, yaw), mul(q(0, roll), q(1, pitch)))
    return camera_pose(jnp.asarray(base_pos), quat, jnp.zeros(3), 0.0)


def test_ray_directions_fov():
    d = np.asarray(ray_directions(CFG))
    assert d.shape == (64, 64, 3)
    np.testing.assert_array_equal(d[..., 0], 1.0)
    # Column 0 is the left of the image (+y), row 0 the top (+z); edges span the FOV.
    assert d[0, 0, 1] > 0 and d[0, 0, 2] > 0 and d[-1, -1, 1] < 0 and d[-1, -1, 2] < 0
    half_px = 0.5 / CFG.focal
    assert d[0, 0, 1] + half_px == pytest.approx(math.tan(math.radians(29.0)), rel=1e-5)
    np.testing.assert_allclose(d[:, ::-1, 1], -d[:, :, 1], atol=1e-7)


def test_flat_ground_matches_analytic_depth(render, flat):
    h, pitch = 0.5, math.radians(30.0)
    cam_pos, cam_rot = camera_pose(jnp.array([0.3, -0.2, h]), IDENTITY, jnp.zeros(3), pitch)
    depth = np.asarray(render(flat, cam_pos, cam_rot, CFG))
    sz = np.asarray(ray_directions(CFG))[:, 0, 2]  # per row
    down = math.sin(pitch) - math.cos(pitch) * sz  # -dz of the ray in the world
    expected = np.where(down > 0, h / np.maximum(down, 1e-9), np.inf)
    expected = np.minimum(expected, CFG.far)[:, None].repeat(64, axis=1)
    np.testing.assert_allclose(depth, expected, atol=0.01)
    assert np.abs(depth - expected).max() < 1e-4
    # Pixels beyond far read far (the top rows here look above the far ground).
    assert np.all(depth[expected >= CFG.far] == CFG.far)
    assert (depth == CFG.far).any() and (depth < CFG.far).any()


def test_box_face_at_known_distance(render, make_tile):
    # Camera at z = 0.5 looking along +x at a large box whose near face is the plane x = 1.5.
    t = make_tile(jnp.array([[2.5, 0.0, 0.5]]), jnp.array([[1.0, 3.0, 3.0]]), -10.0)
    cam_pos, cam_rot = _pose([0.0, 0.0, 0.5])
    depth = np.asarray(render(t, cam_pos, cam_rot, CFG))
    np.testing.assert_allclose(depth, 1.5, atol=1e-4)
    # Yawed by 20 deg: a ray (1, sy, sz) hits x = 1.5 at t = 1.5 / (cos - sin * sy).
    yaw = math.radians(20.0)
    cam_pos, cam_rot = _pose([0.0, 0.0, 0.5], yaw=yaw)
    depth = np.asarray(render(t, cam_pos, cam_rot, CFG))
    sy = np.asarray(ray_directions(CFG))[0, :, 1]
    expected = 1.5 / (math.cos(yaw) - math.sin(yaw) * sy)
    np.testing.assert_allclose(depth, np.broadcast_to(expected, depth.shape), atol=0.01)
    # Beyond far: the same face 5 m away reads far everywhere.
    t_far = make_tile(jnp.array([[6.0, 0.0, 0.5]]), jnp.array([[1.0, 30.0, 30.0]]), -10.0)
    assert np.all(np.asarray(render(t_far, *_pose([0.0, 0.0, 0.5]), CFG)) == CFG.far)


def test_inside_box_or_below_ground_reads_zero(render, make_tile):
    t = make_tile(jnp.array([[0.0, 0.0, 0.5]]), jnp.array([[1.0, 1.0, 1.0]]), -1.0)
    assert np.all(np.asarray(render(t, *_pose([0.0, 0.0, 0.5]), CFG)) == 0.0)
    assert np.all(np.asarray(render(t, *_pose([5.0, 0.0, -2.0]), CFG)) == 0.0)


def _first_ground_row(depth):
    rows = np.nonzero((depth < CFG.far).any(axis=1))[0]
    return rows.min()


def test_pitch_moves_horizon_up_and_roll_is_asymmetric(render, flat):
    level = np.asarray(render(flat, *_pose([0.0, 0.0, 0.5]), CFG))
    down = np.asarray(render(flat, *_pose([0.0, 0.0, 0.5], pitch=math.radians(10.0)), CFG))
    assert _first_ground_row(down) < _first_ground_row(level)
    assert down.mean() < level.mean()
    # Roll to the left (+x rotation lifts the left side): the right half sees nearer ground.
    left_up = np.asarray(render(flat, *_pose([0.0, 0.0, 0.5], pitch=0.3, roll=0.2), CFG))
    right_up = np.asarray(render(flat, *_pose([0.0, 0.0, 0.5], pitch=0.3, roll=-0.2), CFG))
    assert left_up[:, 32:].mean() < left_up[:, :32].mean() - 0.1
    np.testing.assert_allclose(left_up[:, ::-1], right_up, atol=1e-4)


def test_hits_lie_on_the_surface_of_a_slope_tile(render):
    cfg = dataclasses.replace(quadruped_terrain(), rough_boxes=0)
    t = jax.jit(generate, static_argnums=(0, 3))(TerrainType.SLOPE, 9, jax.random.PRNGKey(0),
                                                 cfg)
    cam_pos, cam_rot = camera_pose(jnp.array([1.0, 0.1, 0.4]), IDENTITY,
                                   jnp.array([0.27, 0.0, 0.03]), math.radians(15.0))
    depth = np.asarray(render(t, cam_pos, cam_rot, CFG))
    rays = np.asarray(ray_directions(CFG)) @ np.asarray(cam_rot).T
    hits = np.asarray(cam_pos) + depth[..., None] * rays
    ok = depth < CFG.far
    assert ok.mean() > 0.5
    surface = np.asarray(queries.surface_height(t, jnp.asarray(hits[..., :2])))
    np.testing.assert_allclose(hits[..., 2][ok], surface[ok], atol=0.01)
    assert (hits[..., 2][ok] > 0.1).mean() > 0.3  # many hits are on the ramp itself


def test_culling_is_exact_when_few_boxes_are_near(render):
    cfg = dataclasses.replace(quadruped_terrain(), rough_boxes=0)
    t = jax.jit(generate, static_argnums=(0, 3))(TerrainType.TILT, 5, jax.random.PRNGKey(0),
                                                 cfg)
    pose = camera_pose(jnp.array([1.2, 0.0, 0.3]), IDENTITY, jnp.array([0.27, 0.0, 0.03]), 0.1)
    exact = render(t, *pose, CFG)
    culled = render(t, *pose, dataclasses.replace(CFG, cull_boxes=5))
    np.testing.assert_allclose(culled, exact, atol=1e-6)


def test_normalize_depth():
    d = jnp.array([0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(normalize_depth(d, 2.0), [-0.5, 0.0, 0.5, 0.5])


def test_apply_noise():
    key = jax.random.PRNGKey(0)
    depth = jnp.full((2, 64, 64), 1.0)
    prev = jnp.full((2, 64, 64), 3.0)
    np.testing.assert_array_equal(apply_noise(depth, key, CFG, prev), depth)  # off by default
    noisy_cfg = dataclasses.replace(CFG, noise_std=0.01, noise_std_per_m2=0.02)
    noisy = np.asarray(apply_noise(depth, key, noisy_cfg))
    assert noisy.std() == pytest.approx(0.03, rel=0.1)
    np.testing.assert_array_equal(noisy, apply_noise(depth, key, noisy_cfg))
    assert apply_noise(jnp.full((64, 64), CFG.far), key, noisy_cfg).max() <= CFG.far
    dropped = apply_noise(depth, key, dataclasses.replace(CFG, dropout_prob=1.0))
    np.testing.assert_array_equal(dropped, 0.0)
    frame = apply_noise(depth, key, dataclasses.replace(CFG, frame_drop_prob=1.0), prev)
    np.testing.assert_array_equal(frame, prev)


def test_batched_render_shapes_and_finite(render):
    cfg = dataclasses.replace(quadruped_terrain(), rough_boxes=0)
    gen = jax.jit(generate, static_argnums=(0, 3))
    tiles_ = [gen(tt, 9, jax.random.PRNGKey(0), cfg) for tt in (TerrainType.SLOPE,
                                                                 TerrainType.TILT)]
    batch = jax.tree.map(lambda *a: jnp.stack(a), *tiles_)
    pos = jnp.array([[0.0, 0.0, 0.35], [1.0, 0.0, 0.35]])
    poses = jax.vmap(lambda p: camera_pose(p, IDENTITY, jnp.array([0.27, 0.0, 0.03]), 0.3))(pos)
    depth = jax.jit(jax.vmap(render_depth, in_axes=(0, 0, 0, None)), static_argnums=3)(
        batch, *poses, DepthConfig())
    assert depth.shape == (2, 64, 64) and bool(jnp.all(jnp.isfinite(depth)))
    assert float(depth.min()) >= 0.0 and float(depth.max()) <= 2.0


def test_pitch_down_rot_convention():
    r = np.asarray(pitch_down_rot(jnp.float32(math.radians(30.0))))
    np.testing.assert_allclose(r[:, 0], [math.cos(math.radians(30)), 0, -0.5], atol=1e-6)


@pytest.mark.slow
def test_bench_depth_smoke():
    from viploco.sensing.benchmark import bench_depth

    out = bench_depth(envs=8, repeats=2, seed=0)
    assert out["envs"] == 8 and out["ms_per_batch"] > 0 and out["num_boxes"] == 16
    assert 0.0 < out["mean_depth"] <= 2.0


def test_env_camera_applies_the_configured_noise():
    """The env's depth hook (what the env renders) uses the DepthConfig noise fields: off
    by default (the same image for any key), pixel noise per key when set, the held image
    for a dropped frame."""
    from viploco.env.tile_terrain import TileTerrainConfig, TileTerrainHooks

    tile = generate(TerrainType.CLIMB, 5, jax.random.PRNGKey(0),
                    dataclasses.replace(quadruped_terrain(), rough_boxes=0))
    small = DepthConfig(height=16, width=16)
    pose = (jnp.array([0.0, 0.0, 0.3]), IDENTITY, jnp.asarray(0.5), jnp.array([0.3, 0.0, 0.0]))
    held = jnp.full((16, 16), 0.25)

    def image(depth_cfg: DepthConfig, seed: int) -> np.ndarray:
        hooks = TileTerrainHooks(TileTerrainConfig(depth=depth_cfg), far=2.0)
        return np.asarray(hooks.depth(tile, *pose, 2.0, jax.random.PRNGKey(seed), held))

    clean = image(small, 0)
    np.testing.assert_array_equal(clean, image(small, 1))
    assert np.ptp(clean) > 0.1  # the block is in view
    noisy_cfg = dataclasses.replace(small, noise_std=0.05)
    a, b = image(noisy_cfg, 0), image(noisy_cfg, 1)
    assert 0.005 < np.abs(a - clean).mean() < 0.05 and not np.array_equal(a, b)
    np.testing.assert_array_equal(image(dataclasses.replace(small, frame_drop_prob=1.0), 0),
                                  held)
