"""The MJX env on flat ground, for every robot: standing, shapes, NaN, determinism."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from viploco.env import physics as ph
from viploco.env.config import EnvConfig, RandomizationConfig
from viploco.env.core import LocomotionEnv
from viploco.env.observations import privileged_size, proprio_size
from viploco.env.randomization import sample_domain
from viploco.robots.spec import RobotSpecError, known_robots, load_spec
from viploco.terrain.types import TerrainType

ROBOTS = ("go1", "cassie", "trona1w")
STAND_STEPS = 500  # 10 s at 50 Hz


@pytest.fixture(scope="module", params=ROBOTS)
def stand_run(request):
    robot = request.param
    cfg = EnvConfig(randomization=RandomizationConfig(enabled=False))
    env = LocomotionEnv(cfg, load_spec(robot))
    k1, k2 = jax.random.split(jax.random.PRNGKey(7))
    keys = jnp.stack([k1, k1, k2])

    @jax.jit
    def run(keys):
        s0 = jax.vmap(env.reset)(keys)
        a = jnp.zeros((keys.shape[0], env.action_size))

        def body(s, _):
            s = jax.vmap(env.step, in_axes=(0, 0, None))(s, a, False)
            return s, (s.data.qpos[:, 2], s.done, s.obs.proprio, s.data.qpos[:, :2])
        s, traj = jax.lax.scan(body, s0, None, length=STAND_STEPS)
        return s0, s, traj

    s0, s, (z, done, proprio, xy) = run(keys)
    return env, s0, s, np.asarray(z), np.asarray(done), np.asarray(proprio), np.asarray(xy)


BIPEDS_CANNOT_STAND = (
    "with the fact-sheet gains the bipeds cannot stand at the nominal action: Cassie's toe "
    "joints (Kp 40) are far softer than the ~250 N m/rad that static balance needs, and "
    "TronA1-W is an inverted pendulum on wheels (robots/*/README.md); balance is learned")


def test_stands_ten_seconds_at_nominal_action(stand_run):
    env, _, _, z, done, _, _ = stand_run
    if env.spec.name in ("cassie", "trona1w"):
        # Pinned limitation (not skipped): the episode must end by a fall, from finite states.
        assert done.any(), "a biped stood at the nominal action: update BIPEDS_CANNOT_STAND"
        assert np.all(np.isfinite(z))
        return
    nominal = env.spec.nominal_base_height
    assert not done.any(), "an episode ended while standing at the nominal action"
    settled = z[-250:]  # last 5 s
    assert np.all(np.abs(settled - nominal) <= 0.1 * nominal), (settled.min(), settled.max(), nominal)


def test_observation_shapes_and_finite(stand_run):
    env, s0, s, *_ = stand_run
    nj = env.spec.num_joints
    nf = len(env.spec.feet_geoms)
    P = proprio_size(nj, nj)
    assert s.obs.proprio.shape == (3, P)
    assert s.obs.history.shape == (3, env.cfg.history_length, P)
    assert s.obs.privileged.shape == (3, privileged_size(nf, len(env.spec.penalty_bodies), nj))
    assert s.obs.scan.shape == (3, 187)
    assert s.obs.com_state.shape == (3, 12 + 2 * nj)
    for tree in (s0.obs, s.obs):
        for leaf in jax.tree.leaves(tree):
            assert np.all(np.isfinite(np.asarray(leaf)))
    # history: the newest entry is the current proprio vector
    np.testing.assert_array_equal(np.asarray(s.obs.history[:, -1]), np.asarray(s.obs.proprio))
    assert env.observation_shapes()["proprio"] == (P,)


def test_same_key_same_trajectory(stand_run):
    _, _, _, z, _, proprio, xy = stand_run
    np.testing.assert_array_equal(z[:, 0], z[:, 1])
    np.testing.assert_array_equal(proprio[:, 0], proprio[:, 1])
    assert not np.array_equal(xy[:, 0], xy[:, 2]), "a different key should spawn elsewhere"


def test_domain_samples_inside_ranges():
    cfg = RandomizationConfig()
    keys = jax.random.split(jax.random.PRNGKey(0), 256)
    d = jax.vmap(lambda k: sample_domain(k, cfg, 12, 14, 1))(keys)
    f = np.asarray(d.friction)
    assert f.min() >= 0.5 and f.max() <= 2.0 and f.std() > 0.1
    m = np.asarray(d.added_mass)
    assert m.min() >= 0.0 and m.max() <= 3.0
    assert np.abs(np.asarray(d.com_shift)).max() <= 0.05
    for g in (d.kp_scale, d.kd_scale):
        g = np.asarray(g)
        assert g.shape == (256, 12) and g.min() >= 0.8 and g.max() <= 1.2
    ls = np.asarray(d.link_mass_scale)
    assert np.all(ls[:, [0, 1]] == 1.0) and ls.min() >= 0.8 and ls.max() <= 1.2


def test_unknown_robot_lists_known_robots():
    with pytest.raises(RobotSpecError) as e:
        load_spec("spot")
    for name in known_robots():
        assert name in str(e.value)
    assert set(ROBOTS) <= set(known_robots())


def test_bad_env_config_is_rejected():
    with pytest.raises(ValueError, match="history_length"):
        EnvConfig(history_length=0)
    with pytest.raises(ValueError, match="decimation"):
        dataclasses.replace(EnvConfig().physics, decimation=0)


def test_terrain_names_parse_and_flat_means_the_floor():
    from viploco.env.factory import TERRAIN_CHOICES, parse_terrain, terrain_name

    assert len(set(TERRAIN_CHOICES)) == len(TERRAIN_CHOICES)  # each name means one thing
    for t in TerrainType:
        assert parse_terrain(terrain_name(t)) == t
    assert parse_terrain("rough_flat") == TerrainType.FLAT
    assert parse_terrain("Mixed") is None and parse_terrain("all") is None
    with pytest.raises(ValueError, match="rough_flat"):  # the floor is not a tile type
        parse_terrain("flat")
    with pytest.raises(ValueError, match="unknown terrain 'lava'"):
        parse_terrain("lava")


def test_diverged_physics_ends_the_episode_as_a_fall():
    """A blown-up simulation must end its episode like a fall (reward: the termination
    penalty alone) with no distance credited. Here Cassie's left hip flexion is kicked to 1.5e3 rad/s: without the guard the state
    stays finite, the episode goes on and the step's reward is about -7e20 (squared
    accelerations), which overflowed PPO's value loss in a CPU training run (iteration 4383).
    Cassie, because Go1's only-positive-rewards clipping hides such penalties."""
    env = LocomotionEnv(EnvConfig(randomization=RandomizationConfig(enabled=False)),
                        load_spec("cassie"))
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(3), 2))
    joint = env.c.qvel_joint[2]
    s = s.replace(data=s.data.replace(qvel=s.data.qvel.at[1, joint].set(1.5e3)))
    s1 = jax.jit(jax.vmap(env.step, in_axes=(0, 0, None)))(
        s, jnp.zeros((2, env.action_size)), False)
    m = {k: np.asarray(v) for k, v in s1.metrics.items()}
    assert m["episode/diverged"].tolist() == [0.0, 1.0]
    assert np.asarray(s1.terminated).tolist() == [False, True]
    fall = env.spec.reward_scales["termination"] * env.dt  # -200 x 0.02 s (Table I)
    assert fall == pytest.approx(-4.0)
    assert float(s1.reward[1]) == pytest.approx(fall) and np.isfinite(float(s1.reward[0]))
    assert m["episode/distance"][1] == 0.0
    assert m["episode/return"][1] == pytest.approx(fall)
    for name, v in m.items():
        if name.startswith("reward/"):
            assert v[1] == (pytest.approx(fall) if name == "reward/termination" else 0.0), name
    # the state it continues from is a fresh, finite episode
    assert np.all(np.isfinite(np.asarray(s1.data.qvel))) and int(s1.info.step[1]) == 0


def test_auto_reset_selects_the_integration_state_only():
    """The auto-reset replaces only MuJoCo's integration state (``physics.select_state``),
    not all of mjx.Data: the trajectory after a reset must be bitwise the one of the full
    select, while the derived fields (here ``xpos``) are left stale until the next step."""
    env = LocomotionEnv(EnvConfig(), load_spec("go1"))
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(5), 2))
    s = s.replace(info=s.info.replace(step=s.info.step.at[1].set(env.episode_steps - 1)))
    actions = 0.5 * jax.random.uniform(jax.random.PRNGKey(6), (4, 2, env.action_size),
                                       minval=-1.0, maxval=1.0)

    def rollout(select):
        def run(s):
            def body(s, a):
                s = jax.vmap(env.step)(s, a)
                return s, (s.data.qpos, s.data.qvel, s.obs, s.reward, s.done, s.data.xpos)
            return jax.lax.scan(body, s, actions)[1]
        original = ph.select_state
        ph.select_state = select
        try:
            return jax.jit(run)(s)
        finally:
            ph.select_state = original

    every_leaf = lambda p, new, old: jax.tree.map(lambda a, b: jnp.where(p, a, b), new, old)
    *ref, ref_xpos = rollout(every_leaf)
    *got, got_xpos = rollout(ph.select_state)
    assert np.asarray(ref[4]).tolist()[0] == [False, True]  # env 1 restarted at the first step
    for a, b in zip(jax.tree.leaves(ref), jax.tree.leaves(got), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the two differ where they may: env 1's poses right after its reset (before any physics)
    assert not np.array_equal(np.asarray(ref_xpos[0, 1]), np.asarray(got_xpos[0, 1]))
    np.testing.assert_array_equal(np.asarray(ref_xpos[1:]), np.asarray(got_xpos[1:]))


def test_lag_termination_waits_out_its_grace_after_a_reset_or_resample():
    """At level >= 4 an episode ends when v_x lags the command by > 1.5 m/s, but not within
    lag_grace_s (1 s) of its start or of a command resample: Cassie, spawned at rest with a
    2.5 m/s command, lags by 2.5 m/s at once."""
    from viploco.env.factory import build_env

    env = build_env("cassie", "rough_flat", cfg=EnvConfig(
        randomization=RandomizationConfig(enabled=False)), level=5, curriculum=False)
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 3))
    s = s.replace(info=s.info.replace(command=jnp.tile(jnp.array([2.5, 0.0, 0.0]), (3, 1))))
    grace = env.lag_grace_steps
    assert grace == 50 and env.resample_steps == 500
    # step counts before the step: an episode's first step (1 step since its start), the
    # first step past the grace (50), and the step after a resample boundary (1 since it;
    # the command there is still the 2.5 m/s set above, resampled only at the boundary)
    s = s.replace(info=s.info.replace(step=jnp.array([0, grace - 1, env.resample_steps])))
    s1 = jax.jit(jax.vmap(env.step, in_axes=(0, 0, None)))(
        s, jnp.zeros((3, env.action_size)), False)
    assert np.asarray(s1.terminated).tolist() == [False, True, False]


def test_heading_target_steers_back_to_the_centre_line_only_when_asked():
    """Heading mode's target heading: 0 by default (the fact sheet); with a lookahead L the
    heading that points from a lateral offset y back to y = 0 within L: -atan(y / L)."""
    from viploco.env.core import heading_target

    assert heading_target(jnp.float32(0.3), None) == 0.0
    np.testing.assert_allclose(heading_target(jnp.float32(0.1), 1.0), -np.arctan(0.1),
                               rtol=1e-6)
    np.testing.assert_allclose(heading_target(jnp.float32(-0.5), 0.5), np.pi / 4, rtol=1e-6)
    assert heading_target(jnp.float32(0.0), 2.0) == 0.0
    with pytest.raises(ValueError, match="centerline_lookahead must be > 0"):
        EnvConfig(centerline_lookahead=0.0)
