"""The evaluator on a real (small) env: one compiled rollout shared by every test here.

go1 on climb tiles, 3 envs, 2 s episodes, no randomisation, nominal action: the robot stands,
so every first episode times out without reaching the goal (4 m or more ahead).
"""

import dataclasses

import jax
import numpy as np
import pytest

from viploco.env.config import EnvConfig, RandomizationConfig
from viploco.env.factory import build_env
from viploco.evaluation.controller import scripted_controller, zero_controller
from viploco.evaluation.evaluate import (CellRunner, EvalConfig, cell_key, evaluate, load_trace,
                                         read_results, write_results)
from viploco.terrain.types import TerrainType

EPISODES = 3
HORIZON = 2
BASE = EnvConfig(episode_length_s=2.0, randomization=RandomizationConfig(enabled=False))
CFG = EvalConfig(terrains=(TerrainType.CLIMB,), levels=(1, 8), episodes=EPISODES, env=BASE)


@pytest.fixture(scope="module")
def setup():
    env = build_env("go1", terrain="climb", cfg=CFG.env_config(), curriculum=False)
    controller = scripted_controller(np.zeros(env.action_size), horizon=HORIZON)
    runner = CellRunner(env, controller, EPISODES, record=True)
    first = runner(cell_key(CFG.seed, TerrainType.CLIMB, 1), 1)  # compiles once
    return env, controller, runner, first


def test_standing_episodes_time_out_without_success(setup):
    env, _, runner, res = setup
    assert runner.max_steps == env.episode_steps == 100
    assert res.episodes == EPISODES
    assert res.success_rate == 0.0 and res.fall_rate == 0.0
    assert res.timeout_rate == 1.0 and res.unfinished_rate == 0.0
    assert res.mean_length_s == pytest.approx(2.0)
    np.testing.assert_array_equal(res.per_episode["length"], [100] * EPISODES)
    assert np.all(res.per_episode["goal_x"] >= 4.0)
    assert np.isfinite(res.mean_return) and res.std_return >= 0.0
    assert 0.0 <= res.mean_distance < 0.5  # standing still


def test_trace_is_env0_first_episode_with_aligned_predictions(setup):
    env, _, _, res = setup
    tr = res.trace
    assert tr is not None
    assert tr.qpos.shape == (100, env.mj_model.nq)  # states 0..99; step 100 ended it
    assert tr.predicted_com.shape == (100, HORIZON + 1, 12 + 2 * env.action_size)
    # the scripted controller predicts "no change": entry k = 0 is the state it acted on
    np.testing.assert_allclose(tr.predicted_com[:, 0, 0:3], tr.qpos[:, 0:3], atol=1e-5)
    assert tr.prediction_stride == env.cfg.model_decimation
    assert int(tr.terrain.level) == 1 and int(tr.terrain.terrain_type) == TerrainType.CLIMB
    assert float(tr.terrain.goal_x) == pytest.approx(float(res.per_episode["goal_x"][0]))
    assert not tr.success and not tr.terminated
    assert np.all(np.abs(tr.base_height - env.spec.nominal_base_height) < 0.15)


def test_level_is_traced_and_same_key_same_result(setup):
    _, _, runner, res1 = setup
    res8 = runner(cell_key(CFG.seed, TerrainType.CLIMB, 8), 8)  # no recompilation
    assert int(res8.trace.terrain.level) == 8
    again = runner(cell_key(CFG.seed, TerrainType.CLIMB, 1), 1)
    np.testing.assert_array_equal(again.per_episode["episode_return"],
                                  res1.per_episode["episode_return"])
    np.testing.assert_array_equal(again.trace.qpos, res1.trace.qpos)


def test_evaluate_rows_traces_and_results_files(setup, tmp_path):
    env, controller, _, res1 = setup
    rows = evaluate("go1", "scripted", "none", lambda e: controller, CFG,
                    trace_dir=tmp_path / "traces", env_factory=lambda t: env)
    assert [(r["terrain"], r["level"]) for r in rows] == [("climb", 1), ("climb", 8)]
    for r in rows:
        for k in ("robot", "method", "planner", "terrain", "level", "episodes",
                  "success_rate", "mean_return", "fall_rate", "timeout_rate", "trace"):
            assert k in r
    assert rows[0]["mean_return"] == pytest.approx(res1.mean_return)
    tr = load_trace(tmp_path / "traces" / rows[1]["trace"])
    assert int(tr.terrain.level) == 8
    jp, cp = write_results(rows, tmp_path / "out")
    assert read_results(jp) == rows
    assert [r["level"] for r in read_results(cp)] == [1, 8]


def test_evaluate_rejects_mismatched_envs(setup):
    env, controller, _, _ = setup
    other_cmd = dataclasses.replace(CFG, command_vx=0.3)
    with pytest.raises(ValueError, match="fixed_command"):
        evaluate("go1", "m", "none", lambda e: controller, other_cmd, env_factory=lambda t: env)
    wrong_type = dataclasses.replace(CFG, terrains=(TerrainType.GAP,))
    with pytest.raises(ValueError, match="tile type"):
        evaluate("go1", "m", "none", lambda e: controller, wrong_type, env_factory=lambda t: env)


def test_runner_needs_a_tile_env():
    flat = build_env("go1", terrain="flat")
    with pytest.raises(ValueError, match="tile-terrain env"):
        CellRunner(flat, zero_controller(flat.action_size), 2)


def test_wrong_action_shape_is_reported(setup):
    env, _, _, _ = setup
    bad = zero_controller(env.action_size + 1)
    with pytest.raises(ValueError, match="actions of shape"):
        CellRunner(env, bad, EPISODES, max_steps=1)(jax.random.PRNGKey(0), 0)
