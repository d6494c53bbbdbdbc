"""Camera mount pose and scan dots."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.sensing.camera import camera_pose, quat_to_rot
from viploco.sensing.scandots import ScanConfig, scan_dots, scan_points
from viploco.terrain import tiles
from viploco.terrain.tiles import generate, quadruped_terrain
from viploco.terrain.types import TerrainType

SCAN = ScanConfig()
MOUNT = jnp.array([0.27, 0.0, 0.03])


def test_mount_offset_rotates_with_the_base():
    base = jnp.array([1.0, 2.0, 0.4])
    yaw90 = jnp.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    pos, rot = camera_pose(base, yaw90, MOUNT, 0.0)
    np.testing.assert_allclose(pos, [1.0, 2.27, 0.43], atol=1e-6)
    np.testing.assert_allclose(rot[:, 0], [0.0, 1.0, 0.0], atol=1e-6)  # optical axis = +y
    pos, rot = camera_pose(base, jnp.array([1.0, 0, 0, 0]), MOUNT, math.radians(30.0))
    np.testing.assert_allclose(pos, [1.27, 2.0, 0.43], atol=1e-6)
    np.testing.assert_allclose(rot[:, 0], [math.cos(math.radians(30)), 0, -0.5], atol=1e-6)
    # Pitched base (nose down 90 deg): the forward mount offset now points down.
    pitch90 = jnp.array([math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])
    pos, _ = camera_pose(base, pitch90, MOUNT, 0.0)
    np.testing.assert_allclose(pos, [1.03, 2.0, 0.13], atol=1e-6)


def test_quat_to_rot_is_a_rotation():
    q = jnp.array([0.3, -0.5, 0.2, 0.7])
    r = np.asarray(quat_to_rot(q))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-6)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-6)


def test_scan_points_layout_and_yaw():
    pts = np.asarray(scan_points(jnp.array([1.0, 2.0, 0.5]), jnp.float32(0.0), SCAN))
    assert pts.shape == (187, 3)
    np.testing.assert_allclose(pts[0], [0.2, 1.5, 0.5], atol=1e-6)  # ix 0, iy 0
    np.testing.assert_allclose(pts[1], [0.2, 1.6, 0.5], atol=1e-6)  # iy 1
    np.testing.assert_allclose(pts[11], [0.3, 1.5, 0.5], atol=1e-6)  # ix 1
    turned = np.asarray(scan_points(jnp.array([1.0, 2.0, 0.5]), jnp.float32(math.pi / 2),
                                    SCAN))
    np.testing.assert_allclose(turned[16 * 11 + 5], [1.0, 2.8, 0.5], atol=1e-6)  # (+0.8, 0)


def test_scan_dots_on_flat_ground():
    make = jax.jit(lambda c, h: tiles.from_boxes(c, h, 0.0, num_boxes=2))
    t = make(jnp.array([[0.0, 0.0, tiles.PARKED_Z]]), jnp.full((1, 3), tiles.PARKED_HALF))
    t = t.replace(box_active=jnp.zeros((2,), bool))
    dots = scan_dots(t, jnp.array([0.3, 0.2, 0.5]), jnp.float32(0.7), 0.3, SCAN)
    np.testing.assert_allclose(dots, (0.5 - 0.3) * 5.0, atol=1e-6)  # = 1.0 everywhere
    high = scan_dots(t, jnp.array([0.3, 0.2, 2.0]), jnp.float32(0.7), 0.3, SCAN)
    np.testing.assert_allclose(high, 5.0)  # clipped at +1 m


def test_scan_dots_see_a_crawl_bar():
    cfg = dataclasses.replace(quadruped_terrain(), rough_boxes=0)
    t = jax.jit(generate, static_argnums=(0, 3))(TerrainType.CRAWL, 9, jax.random.PRNGKey(0),
                                                 cfg)
    base = jnp.array([1.4, 0.0, 0.3])
    dots = np.asarray(jax.jit(scan_dots, static_argnums=(3, 4))(t, base, jnp.float32(0.0), 0.3,
                                                                 SCAN))
    x = np.asarray(scan_points(base, jnp.float32(0.0), SCAN))[:, 0]
    under_bar = (x > 2.02) & (x < 2.18)  # the bar spans x in [2, 2.2 .. 2.4]
    assert under_bar.any()
    np.testing.assert_allclose(dots[under_bar], -5.0)  # the bar top (1.215 m) saturates
    np.testing.assert_allclose(dots[x < 1.95], 0.0, atol=1e-6)
