"""Success / return bookkeeping on hand-made step sequences (no env, no compilation)."""

import jax.numpy as jnp
import numpy as np
import pytest

from viploco.evaluation.evaluate import EvalConfig, StepRecord, init_tally, summarize, update_tally
from viploco.terrain.types import TerrainType

GOAL = 4.0


def _run(steps: list[dict[str, list]], x0: list[float], goal: float = GOAL):
    """Fold ``steps`` (dicts of per-env lists) into a tally; returns it as numpy."""
    b = len(x0)
    zeros = np.zeros(b, np.float32)
    first = StepRecord(done=jnp.zeros(b, bool), terminated=jnp.zeros(b, bool),
                       base_x=jnp.asarray(x0, jnp.float32), walked=jnp.asarray(zeros),
                       running_return=jnp.asarray(zeros), final_return=jnp.asarray(zeros),
                       final_distance=jnp.asarray(zeros))
    tally = init_tally(first, jnp.full(b, goal))
    for s in steps:
        rec = StepRecord(
            done=jnp.asarray(s.get("done", [False] * b)),
            terminated=jnp.asarray(s.get("term", [False] * b)),
            base_x=jnp.asarray(s["x"], jnp.float32),
            walked=jnp.asarray(s.get("walked", zeros), jnp.float32),
            running_return=jnp.asarray(s.get("ret", zeros), jnp.float32),
            final_return=jnp.asarray(s.get("final_ret", zeros), jnp.float32),
            final_distance=jnp.asarray(s.get("final_dist", zeros), jnp.float32))
        tally = update_tally(tally, rec)
    return tally


def test_goal_before_failure_is_success_and_timeout_is_failure():
    # env 0: reaches x=4.2 at step 2, then falls at step 3 -> success, fell.
    # env 1: walks to 3.9 and times out at step 3 -> failure (timeout).
    # env 2: falls at step 2 before the goal -> failure (fell).
    steps = [
        {"x": [3.0, 3.0, 2.0], "ret": [1.0, 1.0, 1.0]},
        {"x": [4.2, 3.9, 0.0], "ret": [2.0, 2.0, 0.0], "done": [False, False, True],
         "term": [False, False, True], "final_ret": [0, 0, 1.5], "final_dist": [0, 0, 2.5]},
        {"x": [0.1, 0.2, 4.5], "ret": [0.0, 0.0, 9.0], "done": [True, True, False],
         "term": [True, False, False], "final_ret": [2.5, 3.0, 0], "final_dist": [4.1, 3.8, 0]},
    ]
    t = _run(steps, x0=[0.0, 0.5, 0.0])
    np.testing.assert_array_equal(np.asarray(t.success), [True, False, False])
    np.testing.assert_array_equal(np.asarray(t.terminated), [True, False, True])
    np.testing.assert_array_equal(np.asarray(t.truncated), [False, True, False])
    np.testing.assert_array_equal(np.asarray(t.length), [3, 3, 2])
    np.testing.assert_array_equal(np.asarray(t.success_step), [2, -1, -1])
    np.testing.assert_allclose(np.asarray(t.episode_return), [2.5, 3.0, 1.5])
    np.testing.assert_allclose(np.asarray(t.distance), [4.1, 3.8, 2.5])
    m = summarize(t, dt=0.02)
    assert m["success_rate"] == pytest.approx(1 / 3)
    assert m["success_no_fall_rate"] == 0.0                 # env 0 fell after its goal
    assert m["fall_rate"] == pytest.approx(2 / 3)
    assert m["timeout_rate"] == pytest.approx(1 / 3)
    assert m["unfinished_rate"] == 0.0
    assert m["mean_return"] == pytest.approx(7.0 / 3)
    assert m["std_return"] == pytest.approx(np.std([2.5, 3.0, 1.5]), rel=1e-6)
    assert m["mean_length_s"] == pytest.approx(8 / 3 * 0.02)


def test_second_episode_is_ignored():
    # env 0 falls at step 1; in its second episode it "reaches" the goal and collects return.
    steps = [
        {"x": [0.0], "done": [True], "term": [True], "final_ret": [0.7], "final_dist": [0.3]},
        {"x": [5.0], "ret": [10.0], "walked": [5.0]},
        {"x": [6.0], "ret": [20.0], "done": [True], "final_ret": [30.0], "final_dist": [6.0]},
    ]
    t = _run(steps, x0=[0.0])
    assert not bool(t.success[0])
    assert bool(t.terminated[0]) and not bool(t.truncated[0])
    assert float(t.episode_return[0]) == pytest.approx(0.7)
    assert float(t.distance[0]) == pytest.approx(0.3)
    assert int(t.length[0]) == 1


def test_goal_seen_only_on_the_reset_state_does_not_count():
    # The state returned by the ending step is the NEXT episode's first state: its x says
    # nothing about the finished episode.
    t = _run([{"x": [9.0], "done": [True], "final_ret": [1.0]}], x0=[0.0])
    assert not bool(t.success[0])


def test_running_episode_uses_running_values_and_counts_as_failure():
    steps = [{"x": [1.0], "ret": [0.5], "walked": [1.0]},
             {"x": [2.0], "ret": [1.25], "walked": [2.0]}]
    t = _run(steps, x0=[0.0])
    m = summarize(t, dt=0.02)
    assert m["success_rate"] == 0.0 and m["unfinished_rate"] == 1.0
    assert m["timeout_rate"] == 0.0 and m["fall_rate"] == 0.0
    assert m["mean_return"] == pytest.approx(1.25)
    assert m["mean_distance"] == pytest.approx(2.0)


def test_success_is_sticky_and_uses_each_envs_goal():
    b = 2
    first = StepRecord(done=jnp.zeros(b, bool), terminated=jnp.zeros(b, bool),
                       base_x=jnp.zeros(b), walked=jnp.zeros(b), running_return=jnp.zeros(b),
                       final_return=jnp.zeros(b), final_distance=jnp.zeros(b))
    tally = init_tally(first, jnp.array([1.0, 5.0]))
    for x in (1.5, 0.2):  # env 0 passes its goal 1.0 then walks back; env 1 never reaches 5.0
        rec = first.replace(base_x=jnp.full(b, x))
        tally = update_tally(tally, rec)
    np.testing.assert_array_equal(np.asarray(tally.success), [True, False])
    np.testing.assert_array_equal(np.asarray(tally.success_step), [1, -1])


def test_eval_config_validation():
    cfg = EvalConfig()
    assert cfg.episodes == 20 and cfg.command_vx == 0.6 and cfg.levels == tuple(range(10))
    assert cfg.env_config().fixed_command == (0.6, 0.0)
    with pytest.raises(ValueError, match="levels"):
        EvalConfig(levels=(10,))
    with pytest.raises(ValueError, match="TerrainType"):
        EvalConfig(terrains=("climb",))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="episodes"):
        EvalConfig(episodes=0)
    assert EvalConfig(terrains=(TerrainType.GAP,)).terrains == (TerrainType.GAP,)


def test_chunk_length_divides_the_rollout():
    from viploco.evaluation.evaluate import chunk_length

    assert chunk_length(1000) == 50 and chunk_length(750) == 50 and chunk_length(200) == 50
    assert chunk_length(120) == 40 and chunk_length(30) == 10
    assert chunk_length(50) == 25        # more than one chunk when a divisor allows it
    assert chunk_length(37) == 37        # no divisor: one chunk (no progress in between)
    for n in (1000, 120, 30, 37, 7):
        assert n % chunk_length(n) == 0


def test_eval_config_rejects_repeated_cells():
    from viploco.evaluation.evaluate import EvalConfig
    from viploco.terrain.types import TerrainType

    with pytest.raises(ValueError, match="levels .* repeats"):
        EvalConfig(levels=(3, 3))
    with pytest.raises(ValueError, match="terrains .* repeats"):
        EvalConfig(terrains=(TerrainType.CLIMB, TerrainType.CLIMB))


def test_tally_on_a_real_env_scores_the_goal_a_fall_and_only_the_first_episode():
    """The bookkeeping on real env states (the scripted tests above feed it by hand): Go1 on
    climb level 5 with 0.2 s (10-step) episodes; env 0 starts upside down (a fall on its
    first step), env 1 is placed 0.2 m past its tile's goal. Three more steps run after the
    time limit: the second episodes must not count."""
    import jax

    from viploco.env.config import EnvConfig
    from viploco.env.factory import build_env
    from viploco.evaluation.evaluate import cell_key, cell_tiles, split_cell_key, step_record

    cfg = EvalConfig(terrains=(TerrainType.CLIMB,), levels=(5,), episodes=2,
                     env=EnvConfig(episode_length_s=0.2))
    env = build_env("go1", terrain="climb", cfg=cfg.env_config(), curriculum=False)
    keys = split_cell_key(cell_key(0, TerrainType.CLIMB, 5), 2)
    tiles = cell_tiles(int(TerrainType.CLIMB), 5, keys.tile, env.terrain.cfg.tiles)
    s = jax.jit(jax.vmap(env.reset_with_terrain))(keys.env, tiles)
    goal = s.info.terrain.goal_x
    q = s.data.qpos.at[0, 3:7].set(jnp.array([0.0, 1.0, 0.0, 0.0]))   # env 0: upside down
    q = q.at[1, 0].set(goal[1] + 0.2)                                  # env 1: past the goal
    s = s.replace(data=s.data.replace(qpos=q))
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, None)))
    tally = init_tally(step_record(s), goal)
    rewards = []
    for _ in range(13):
        s = step(s, jnp.zeros((2, env.action_size)), False)
        rewards.append(np.asarray(s.reward))
        tally = update_tally(tally, step_record(s))
    rewards = np.stack(rewards)
    np.testing.assert_array_equal(np.asarray(tally.success), [False, True])
    np.testing.assert_array_equal(np.asarray(tally.terminated), [True, False])
    np.testing.assert_array_equal(np.asarray(tally.truncated), [False, True])
    np.testing.assert_array_equal(np.asarray(tally.length), [1, 10])
    np.testing.assert_allclose(np.asarray(tally.episode_return),
                               [rewards[0, 0], rewards[:10, 1].sum()], rtol=1e-5)
    m = summarize(tally, env.dt)
    assert m["success_rate"] == 0.5 and m["success_no_fall_rate"] == 0.5
    assert m["fall_rate"] == 0.5 and m["timeout_rate"] == 0.5
