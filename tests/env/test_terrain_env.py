"""Every robot spawned on every tile type at level 0, held at the nominal action for 5 s.

One compilation per robot: the env is built once on the 'mixed' terrain hooks and
``reset_with_terrain`` is vmapped over one tile per :class:`TerrainType` (traced type),
followed by a jitted ``lax.scan`` of 250 policy steps with zero action and no depth refresh,
domain randomisation off.

Go1 stands on every type. The bipeds cannot stand at the nominal action with the fact-sheet
gains (Cassie's soft toe joints topple it; TronA1-W is an inverted pendulum on wheels, see
robots/*/README.md): their standing check is an expected failure (strict, so that it shows
if it ever starts to pass), and what is checked instead is that they fall cleanly (a failure
termination from a fallen, finite state, not a blow-up). The biped rollouts take minutes to
compile on CPU and are marked slow.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.env.config import EnvConfig, RandomizationConfig
from viploco.env.factory import build_env
from viploco.sensing.camera import quat_to_rot
from viploco.terrain.queries import surface_height
from viploco.terrain.tiles import TerrainConfig, generate
from viploco.terrain.types import NUM_TYPES, TerrainType

STEPS = 250  # 5 s at 50 Hz
SETTLE = 100  # the last 2 s are checked
HEIGHT_TOL = 0.1  # |base height above the feet's surface - nominal| <= 10 % of nominal
DUP = int(TerrainType.DISCRETE)  # env NUM_TYPES repeats this type with the same key
SLOW_BIPED = pytest.mark.slow
BIPED_CANNOT_STAND = pytest.mark.xfail(
    strict=True,
    reason="known limitation: the bipeds fall at the nominal action with the fact-sheet gains "
           "(Cassie: toe Kp 40 << toppling stiffness; TronA1-W: inverted pendulum on wheels, "
           "legs buckle); see robots/cassie/README.md and robots/trona1w/README.md")


def _tile_types_and_keys() -> tuple[jax.Array, jax.Array]:
    types = jnp.concatenate([jnp.arange(NUM_TYPES, dtype=jnp.int32),
                             jnp.array([DUP], jnp.int32)])
    keys = jax.random.split(jax.random.PRNGKey(11), NUM_TYPES)
    return types, jnp.concatenate([keys, keys[DUP:DUP + 1]])


@pytest.fixture(scope="module")
def rollout(request):
    """(env, first state, last state, per-step records (T, B, ...)) for request.param."""
    robot = request.param
    env = build_env(robot, "mixed", curriculum=False,
                    cfg=EnvConfig(randomization=RandomizationConfig(enabled=False)))
    tiles_cfg = env.terrain.cfg.tiles
    feet = jnp.asarray(env.index.foot_geoms)

    @jax.jit
    def run(types, keys):
        split = jax.vmap(jax.random.split)(keys)
        tiles = jax.vmap(lambda t, k: generate(t, 0, k, tiles_cfg))(types, split[:, 0])
        s0 = jax.vmap(env.reset_with_terrain)(split[:, 1], tiles)
        action = jnp.zeros((types.shape[0], env.action_size))

        def body(s, _):
            s = jax.vmap(env.step, in_axes=(0, 0, None))(s, action, False)
            qpos = s.data.qpos
            foot_xy = s.data.geom_xpos[:, feet, :2]
            foot_surface = jax.vmap(surface_height)(s.info.terrain, foot_xy).mean(axis=-1)
            obs_finite = jnp.stack([jnp.all(jnp.isfinite(x), axis=tuple(range(1, x.ndim)))
                                    for x in jax.tree.leaves(s.obs)]).all(axis=0)
            rec = {"z": qpos[:, 2], "xy": qpos[:, :2], "foot_surface": foot_surface,
                   "up": jax.vmap(quat_to_rot)(qpos[:, 3:7])[:, 2, 2],
                   "terminated": s.terminated, "done": s.done, "obs_finite": obs_finite,
                   "qpos_finite": jnp.all(jnp.isfinite(qpos), axis=-1)}
            return s, rec

        s, recs = jax.lax.scan(body, s0, None, length=STEPS)
        return s0, s, recs

    s0, s, recs = run(*_tile_types_and_keys())
    return env, s0, s, jax.tree.map(np.asarray, recs)


def _standing_report(env, s0, recs) -> list[str]:
    """Why each tile type's env did not stand (empty if all stood)."""
    nominal = env.spec.nominal_base_height
    origin = np.asarray(s0.info.origin)
    bad = []
    for i, t in enumerate(TerrainType):
        if recs["done"][:, i].any():
            bad.append(f"{t.name}: episode ended at step {int(np.argmax(recs['done'][:, i]))}")
            continue
        rel = recs["z"][-SETTLE:, i] - recs["foot_surface"][-SETTLE:, i]
        if np.any(np.abs(rel - nominal) > HEIGHT_TOL * nominal):
            bad.append(f"{t.name}: base {rel.min():.3f}..{rel.max():.3f} m above the feet's "
                       f"surface, nominal {nominal:.3f}")
        if recs["up"][:, i].min() < 0.95:
            bad.append(f"{t.name}: tilted, base up-vector z down to {recs['up'][:, i].min():.2f}")
        drift = np.linalg.norm(recs["xy"][-1, i] - origin[i, :2])
        if drift > 0.1:
            bad.append(f"{t.name}: drifted {drift:.2f} m from the spawn point")
    return bad


@pytest.mark.parametrize("rollout", ["go1"], indirect=True)
def test_go1_stands_five_seconds_on_every_type(rollout):
    env, s0, _, recs = rollout
    types = np.asarray(s0.info.terrain.terrain_type)
    np.testing.assert_array_equal(types[:NUM_TYPES], np.arange(NUM_TYPES))
    np.testing.assert_array_equal(np.asarray(s0.info.terrain.level), 0)
    bad = _standing_report(env, s0, recs)
    assert not bad, "Go1 did not stand at the nominal action:\n" + "\n".join(bad)


@pytest.mark.parametrize("rollout", [
    pytest.param("cassie", marks=[SLOW_BIPED, BIPED_CANNOT_STAND]),
    pytest.param("trona1w", marks=[SLOW_BIPED, BIPED_CANNOT_STAND]),
], indirect=True)
def test_biped_stands_five_seconds_on_every_type(rollout):
    env, s0, _, recs = rollout
    bad = _standing_report(env, s0, recs)
    assert not bad, f"{env.spec.name} did not stand at the nominal action:\n" + "\n".join(bad)


@pytest.mark.parametrize("rollout", [
    pytest.param("cassie", marks=SLOW_BIPED),
    pytest.param("trona1w", marks=SLOW_BIPED),
], indirect=True)
def test_biped_falls_by_failure_termination_not_blow_up(rollout):
    """Each episode ends by a termination (not the timeout), after a real fall from a finite
    state: the last state before the terminating step is tilted or low."""
    env, s0, _, recs = rollout
    nominal = env.spec.nominal_base_height
    origin = np.asarray(s0.info.origin)
    assert recs["qpos_finite"].all() and recs["obs_finite"].all()
    for i, t in enumerate(TerrainType):
        term = recs["terminated"][:, i]
        assert term.any(), f"{env.spec.name} on {t.name}: no failure termination in 5 s"
        np.testing.assert_array_equal(recs["done"][:, i], term)  # no timeouts in 5 s
        first = int(np.argmax(term))
        assert first >= 10, f"{t.name}: ended at step {first}, right after the spawn"
        rel = recs["z"][first - 1, i] - origin[i, 2]
        up = recs["up"][first - 1, i]
        assert rel < 0.75 * nominal or up < 0.8, (
            f"{env.spec.name} on {t.name}: terminated from a standing state "
            f"(height {rel:.2f} m, up {up:.2f}): not a fall")


@pytest.mark.parametrize("rollout", [
    "go1",
    pytest.param("cassie", marks=SLOW_BIPED),
    pytest.param("trona1w", marks=SLOW_BIPED),
], indirect=True)
def test_shapes_and_finite(rollout):
    env, s0, s, recs = rollout
    b = NUM_TYPES + 1
    nj = env.spec.num_joints
    assert s.obs.scan.shape == (b, 187)
    assert s.obs.depth.shape == (b, 64, 64)
    assert s.obs.com_state.shape == (b, 12 + 2 * nj)
    assert s.data.qpos.shape[0] == b
    for tree in (s0.obs, s.obs):
        for leaf in jax.tree.leaves(tree):
            assert np.all(np.isfinite(np.asarray(leaf)))
    assert recs["obs_finite"].all() and recs["qpos_finite"].all()
    depth0 = np.asarray(s0.obs.depth)
    assert depth0.min() >= -0.5 and depth0.max() <= 0.5
    # The spawn depth image sees the tile: not all pixels at the far clip on every type.
    assert np.all((depth0 < 0.5 - 1e-6).reshape(b, -1).any(axis=-1))
    # The centre scan dot (offset (0, 0), index 8 * 11 + 5) samples the surface right under
    # the base, which spawns spawn_height above it: 5 * clip(spawn_height - height_norm, +-1).
    expect = 5.0 * np.clip(env.spec.spawn_height - env.spec.height_norm, -1.0, 1.0)
    np.testing.assert_allclose(np.asarray(s0.obs.scan)[:, 8 * 11 + 5], expect, atol=1e-4)


@pytest.mark.parametrize("rollout", ["go1"], indirect=True)
def test_same_key_same_first_state_and_trajectory(rollout):
    _, s0, s, recs = rollout
    a, b = DUP, NUM_TYPES
    for leaf in jax.tree.leaves(s0):
        leaf = np.asarray(leaf)
        np.testing.assert_array_equal(leaf[a], leaf[b])
    for name in ("z", "xy", "up"):
        np.testing.assert_array_equal(recs[name][:, a], recs[name][:, b])
    # Different keys spawn at different points.
    origin = np.asarray(s0.info.origin)
    assert len({tuple(o) for o in origin[:NUM_TYPES].round(6)}) == NUM_TYPES


def test_same_key_same_terrain():
    cfg = TerrainConfig()
    k1, k2 = jax.random.split(jax.random.PRNGKey(5))
    gen = jax.jit(lambda t, k: generate(t, 3, k, cfg))
    for t in TerrainType:
        a, b = gen(int(t), k1), gen(int(t), k1)
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # Random content differs between keys (discrete blocks; bumps on rough tiles).
    for t in (TerrainType.DISCRETE, TerrainType.SLOPE):
        a, c = gen(int(t), k1), gen(int(t), k2)
        assert not np.array_equal(np.asarray(a.box_center), np.asarray(c.box_center)), t.name
