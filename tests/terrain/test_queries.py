"""Surface height, on_edge and inside_any_box against hand-built boxes."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.terrain import queries, tiles
from viploco.terrain.tiles import generate, quadruped_terrain
from viploco.terrain.types import TerrainType

CLEAN = dataclasses.replace(quadruped_terrain(), rough_boxes=0)


@pytest.fixture(scope="module")
def stairs():
    """Stairs up, level 5: rise 0.14 m, tread 0.30 m, first nose at x = 1.5."""
    return jax.jit(generate, static_argnums=(0, 3))(TerrainType.STAIRS_UP, 5,
                                                   jax.random.PRNGKey(0), CLEAN)


@pytest.fixture(scope="module")
def ramp():
    """One box pitched so that its top face rises at 20 deg towards +x, plus a flat block."""
    angle = math.radians(20.0)
    make = jax.jit(lambda c, h, p: tiles.from_boxes(c, h, ground_z=-1.0, pitch=p,
                                                    edge=jnp.array([False, True]),
                                                    num_boxes=4))
    return make(jnp.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.25]]),
                jnp.array([[1.0, 1.0, 0.1], [0.5, 0.5, 0.25]]),
                jnp.array([-angle, 0.0])), angle


def test_surface_height_on_pitched_box(ramp):
    terrain, angle = ramp
    xs = jnp.linspace(-0.8, 0.8, 9)
    h = queries.surface_height(terrain, jnp.stack([xs, jnp.zeros_like(xs)], -1))
    expected = np.asarray(xs) * math.tan(angle) + 0.1 / math.cos(angle)
    np.testing.assert_allclose(h, expected, atol=1e-5)
    # Outside every box: the ground; on the flat block: its top.
    rest = queries.surface_height(terrain, jnp.array([[3.0, 0.0], [5.2, 0.3], [0.0, 1.5]]))
    np.testing.assert_allclose(rest, [-1.0, 0.5, -1.0], atol=1e-6)
    # Batched leading shape is kept.
    assert queries.surface_height(terrain, jnp.zeros((2, 5, 2))).shape == (2, 5)


def test_on_edge_at_stair_nose_not_mid_tread(stairs):
    rise, tread, x0 = 0.14, 0.30, 1.5
    top = 3 * rise  # step 2 (third step) top
    pts = jnp.array([
        [x0 + 2 * tread + 0.02, 0.0, top + 0.02],  # on the nose of step 2
        [x0 + 2.5 * tread, 0.0, top + 0.02],  # mid-tread
        [x0 + 3 * tread - 0.02, 0.0, top + 0.02],  # inner corner (back of step 2's tread)
        [x0 + 2 * tread + 0.02, 0.0, top + 0.5],  # above the nose, in the air
        [x0 - 0.5, 0.0, 0.02],  # platform, far from the first nose
        [x0 - 0.03, 0.0, 0.02],  # platform, just before the first riser: the plane is no box
    ])
    assert queries.on_edge(stairs, pts).tolist() == [True, False, True, False, False, False]
    assert queries.on_edge(stairs, pts[:2], margin=0.2).tolist() == [True, True]


def test_on_edge_only_for_edge_boxes(ramp):
    terrain, _ = ramp
    pts = jnp.array([[0.98, 0.0, 0.44], [4.52, 0.0, 0.52], [5.0, 0.0, 0.52]])
    # The ramp is not an edge box; the flat block's boundary is, its centre is not.
    assert queries.on_edge(terrain, pts).tolist() == [False, True, False]


def test_inside_any_box(stairs):
    pts = jnp.array([[1.6, 0.0, 0.05], [1.6, 0.0, 0.2], [1.6, 3.9, 0.1], [1.6, 4.1, 0.1],
                     [0.0, 0.0, -100.0]])  # the last one is at a parked slot: inactive
    assert queries.inside_any_box(stairs, pts).tolist() == [True, False, True, False, False]
    assert queries.inside_any_box(stairs, jnp.zeros((3, 2, 3))).shape == (3, 2)


def test_touches_ground_and_grown_box(ramp):
    """Spheres of radius 0.05: just inside / just outside the ground and the flat block."""
    terrain, _ = ramp
    r = 0.05
    pts = jnp.array([
        [3.0, 0.0, -1.0 + r - 1e-3],   # ground at -1: touching
        [3.0, 0.0, -1.0 + r + 1e-3],   # just above
        [5.0, 0.0, 0.5 + r - 1e-3],    # block top at 0.5: touching
        [5.0, 0.0, 0.5 + r + 1e-3],    # just above the block
        [5.5 + r - 1e-3, 0.0, 0.25],   # beside the block's +x face, within r
        [5.5 + r + 1e-3, 0.0, 0.25],   # beside, beyond r
    ])
    hit = queries.touches(terrain, pts, jnp.full((6,), r))
    assert np.asarray(hit).tolist() == [True, False, True, False, True, False]
    # Leading shape kept; radius broadcasts.
    assert queries.touches(terrain, jnp.zeros((2, 3, 3)), jnp.zeros((2, 1))).shape == (2, 3)
