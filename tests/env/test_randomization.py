"""Domain randomisation and the env's random draws: one draw cut into pieces, mapped onto
the config's ranges; the reset candidate's tile and episode keys independent."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.env.config import EnvConfig, RandomizationConfig
from viploco.env.core import LocomotionEnv
from viploco.env.randomization import (
    between,
    domain_draws,
    domain_from_uniforms,
    draw_uniforms,
    nominal_domain,
)
from viploco.robots.spec import load_spec


def test_draw_uniforms_cuts_one_draw_in_order():
    key = jax.random.PRNGKey(3)
    a, b, c = draw_uniforms(key, (2, 3), (), (4,))
    assert a.shape == (2, 3) and b.shape == () and c.shape == (4,)
    flat = np.asarray(jax.random.uniform(key, (11,)))
    np.testing.assert_array_equal(np.asarray(a).ravel(), flat[:6])
    assert float(b) == flat[6]
    np.testing.assert_array_equal(np.asarray(c), flat[7:])


def test_between_maps_the_unit_interval_linearly():
    np.testing.assert_allclose(np.asarray(between(jnp.array([0.0, 0.25, 1.0]), -2.0, 6.0)),
                               [-2.0, 0.0, 6.0])


def test_domain_from_uniforms_hits_the_range_ends():
    cfg, nj, nb, base = RandomizationConfig(), 12, 14, 1
    (n,) = domain_draws(nj, nb)
    assert n == 5 + nb + 2 * nj
    lo = domain_from_uniforms(jnp.zeros(n), cfg, nj, nb, base)
    hi = domain_from_uniforms(jnp.ones(n), cfg, nj, nb, base)
    assert float(lo.friction) == cfg.friction[0] and float(hi.friction) == cfg.friction[1]
    assert float(lo.added_mass) == cfg.added_base_mass[0]
    assert float(hi.added_mass) == cfg.added_base_mass[1]
    np.testing.assert_allclose(np.asarray(lo.com_shift), -cfg.com_shift)
    np.testing.assert_allclose(np.asarray(hi.com_shift), cfg.com_shift)
    for d, end in ((lo, 0), (hi, 1)):
        ls = np.asarray(d.link_mass_scale)
        assert ls.shape == (nb,) and ls[0] == 1.0 and ls[base] == 1.0  # world and base kept
        np.testing.assert_allclose(ls[2:], cfg.link_mass_scale[end])
        np.testing.assert_allclose(np.asarray(d.kp_scale), cfg.kp_scale[end])
        np.testing.assert_allclose(np.asarray(d.kd_scale), cfg.kd_scale[end])
    # the pieces are distinct parts of u: a ramp gives distinct per-joint gains
    ramp = domain_from_uniforms(jnp.linspace(0.0, 0.99, n), cfg, nj, nb, base)
    assert len(set(np.asarray(ramp.kp_scale).round(6))) == nj
    assert not np.allclose(np.asarray(ramp.kp_scale), np.asarray(ramp.kd_scale))


def test_domain_from_uniforms_checks_its_input_and_the_switch():
    cfg = RandomizationConfig()
    with pytest.raises(ValueError, match=r"expected \(43,\)"):
        domain_from_uniforms(jnp.zeros(40), cfg, 12, 14, 1)
    off = domain_from_uniforms(jnp.zeros(43), RandomizationConfig(enabled=False), 12, 14, 1)
    for a, b in zip(jax.tree.leaves(off), jax.tree.leaves(nominal_domain(12, 14)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_reset_candidate_tile_and_episode_keys_are_independent():
    """One key handed to both the terrain's next tile and the new episode would give both
    the same leading sub-keys (split(k, 2) is a prefix of split(k, 7)), correlating the tile
    with the episode's DR draws. The step must give each a key of its own."""
    env = LocomotionEnv(EnvConfig(), load_spec("go1"))
    seen = {}
    next_episode, reset_episode = env.terrain.next_episode, env._reset_episode

    def record_tile(terrain, walked, commanded, key):
        seen["tile"] = key
        return next_episode(terrain, walked, commanded, key)

    def record_episode(key, terrain):
        seen["episode"] = key
        return reset_episode(key, terrain)

    state = env.reset(jax.random.PRNGKey(0))
    env.terrain.next_episode, env._reset_episode = record_tile, record_episode

    def keys(s):
        env.step(s, jnp.zeros(env.action_size))
        return seen["tile"], seen["episode"], s.info.key

    tile, episode, running = (np.asarray(k) for k in jax.jit(keys)(state))
    firsts = {tuple(np.asarray(jax.random.split(k, 2)[0])) for k in (tile, episode, running)}
    assert len(firsts) == 3  # no two share their first sub-key
    assert len({tuple(tile), tuple(episode), tuple(running)}) == 3


def test_action_latency_makes_the_previous_action_act_for_a_substep():
    """With latency on, the first 0..L substeps of a step still apply the previous action's
    PD target, so the previous action changes the physics; with L = 0 it does not."""
    from viploco.env.config import EnvConfig, RandomizationConfig
    from viploco.env.core import LocomotionEnv
    from viploco.robots.spec import load_spec

    def qpos_after(latency: int, last: float) -> np.ndarray:
        env = LocomotionEnv(EnvConfig(randomization=RandomizationConfig(
            latency_substeps=latency)), load_spec("go1"))
        s = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 8))
        s = s.replace(info=s.info.replace(last_action=jnp.full_like(s.info.last_action, last)))
        s1 = jax.vmap(env.step, in_axes=(0, 0, None))(s, jnp.zeros((8, env.action_size)), False)
        return s1.data.qpos

    jitted = jax.jit(qpos_after, static_argnums=0)
    step = lambda latency, last: np.asarray(jitted(latency, last))  # noqa: E731
    np.testing.assert_array_equal(step(0, 0.0), step(0, 1.0))
    lagged = np.abs(step(4, 0.0) - step(4, 1.0)).max(axis=1) > 1e-6   # L = 4: lag 0..4
    assert 3 <= lagged.sum() <= 8                                      # ~4/5 of the envs


def test_curriculum_distance_is_measured_from_the_tile_centre():
    """The curriculum's pass mark (4 m) is tied to the obstacles, which sit at fixed x in
    the tile: the distance handed to the terrain is from the tile's centre (0, 0), not from
    the noisy spawn, while ``episode/distance`` stays the distance walked from the spawn."""
    from viploco.env.factory import build_env

    env = build_env("go1", "flat")
    seen = {}
    next_episode = env.terrain.next_episode

    def record(terrain, walked, commanded, key):
        seen["walked"] = walked
        return next_episode(terrain, walked, commanded, key)

    s = env.reset(jax.random.PRNGKey(0))
    data = s.data.replace(qpos=s.data.qpos.at[0:2].set(jnp.array([4.5, 0.0])))
    s = s.replace(data=data, info=s.info.replace(origin=jnp.array([1.5, 0.0, 0.0]),
                                                 step=jnp.asarray(10**6, jnp.int32)))
    env.terrain.next_episode = record

    def step(st):
        out = env.step(st, jnp.zeros(env.action_size))
        return seen["walked"], out.metrics["episode/distance"], out.done

    walked, distance, done = jax.jit(step)(s)
    assert bool(done)  # the time limit ends the episode
    assert float(walked) == pytest.approx(4.5, abs=0.05)  # from the centre
    assert float(distance) == pytest.approx(3.0, abs=0.05)  # from the spawn


def test_pushes_set_the_base_xy_velocity_and_can_be_switched_off():
    """With a push due every step (interval = one policy step) and push velocity 0, a push
    sets the base xy velocity to exactly 0 after the step; ``pushes=False`` leaves the
    physics' velocity, with the rest of the randomisation unchanged."""
    spec = load_spec("go1")

    def vxy_after(pushes: bool) -> np.ndarray:
        r = RandomizationConfig(pushes=pushes, push_interval_s=0.02, push_velocity=0.0)
        env = LocomotionEnv(EnvConfig(randomization=r), spec)
        assert env.push_steps == 1

        @jax.jit  # one compiled reset + step (run eagerly, op by op, it took ~30 s)
        def run(keys):
            s = jax.vmap(env.reset)(keys)
            zero = jnp.zeros((4, env.action_size))
            return jax.vmap(env.step, in_axes=(0, 0, None))(s, zero, False).data.qvel[:, 0:2]

        return np.asarray(run(jax.random.split(jax.random.PRNGKey(0), 4)))

    np.testing.assert_array_equal(vxy_after(True), 0.0)
    free = vxy_after(False)
    assert np.isfinite(free).all() and np.abs(free).max() > 1e-3   # reset gives U(±0.5) m/s
