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


def test_on_edge_at_stair_noses_and_risers(stairs):
    rise, tread, x0 = 0.14, 0.30, 1.5
    top = 3 * rise  # step 2 (third step) top
    pts = jnp.array([
        [x0 + 2 * tread + 0.02, 0.0, top + 0.02],  # on the nose of step 2
        [x0 + 2.5 * tread, 0.0, top + 0.02],  # mid-tread: 0.15 m before the next riser
        [x0 + 3 * tread - 0.02, 0.0, top + 0.02],  # inner corner (back of step 2's tread)
        [x0 + 2 * tread + 0.02, 0.0, top + 0.5],  # above the nose, in the air
        [x0 - 0.5, 0.0, 0.02],  # platform, far from the first nose
        [x0 - 0.03, 0.0, 0.02],  # platform, just before the first riser (its lower side)
        [x0 - 0.25, 0.0, 0.02],  # platform, beyond the lower-side band (0.2 m)
        [x0 + 2 * tread + 0.02, 3.8, top + 0.02],  # nose, 2 cm inside the steps' y side
    ])
    # a 0.30 m tread lies almost wholly in the bands (as in the public mask; feet_edge is
    # off on stairs): only a narrower lower-side band frees the middle of the tread
    assert queries.on_edge(stairs, pts).tolist() == [True, True, True, False, False, True,
                                                     False, True]
    assert queries.on_edge(stairs, pts, low_margin=0.1).tolist() == [
        True, False, True, False, False, True, False, True]
    assert not queries.on_edge(stairs, pts[5:6], low_margin=0.0)[0]


def test_on_edge_band_around_a_climb_block():
    """A level-9 climb block (0.54 m): the band covers the 5 cm on top of the riser and the
    drop and 0.2 m of ground in front of the riser and after the drop (the public mask's
    lower side, 0.15-0.25 m), x only: not the block's y sides, not its middle."""
    cfg = dataclasses.replace(CLEAN, climb_length=(1.1, 1.1000001))
    t = generate(TerrainType.CLIMB, 9, jax.random.PRNGKey(0), cfg)
    xs = np.round(np.arange(1.5, 3.6, 0.01), 3)
    h = np.asarray(queries.surface_height(t, jnp.stack([jnp.asarray(xs), jnp.zeros(len(xs))],
                                                       -1)))
    feet = jnp.asarray(np.stack([xs, np.zeros_like(xs), h + 0.02], -1), jnp.float32)
    edge = np.asarray(queries.on_edge(t, feet))
    spans, start = [], None
    for x, e, nxt in zip(xs, edge, np.append(edge[1:], False)):
        start = x if e and start is None else start
        if e and not nxt:
            spans.append((start, x))
            start = None
    (a0, a1), (b0, b1) = spans  # riser at 2.0, drop at 3.1
    assert (a0, a1) == pytest.approx((1.80, 2.05), abs=0.011)
    assert (b0, b1) == pytest.approx((3.05, 3.30), abs=0.011)
    top = float(h[np.argmin(np.abs(xs - 2.5))])
    side = jnp.array([[2.5, y, top + 0.02] for y in (0.0, 2.47, 2.6)], jnp.float32)
    assert not np.asarray(queries.on_edge(t, side)).any()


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
