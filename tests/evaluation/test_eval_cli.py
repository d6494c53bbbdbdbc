"""`viploco-eval --planner mppi --preset smoke` end to end on a smoke-trained policy bundle."""

import json

import pytest

from viploco.cli.eval import main
from viploco.evaluation.stats import wilson


def test_eval_smoke_with_planner(smoke_run, tmp_path):
    out = tmp_path / "ev"
    # 4 s episodes (the preset's 15 s is pinned below): this checks the plumbing, and the
    # smoke-trained policy cannot reach a goal anyway
    main(["--robot", "go1", "--checkpoint", str(smoke_run / "policy"), "--planner", "mppi",
          "--preset", "smoke", "--episode-s", "4", "--no-pushes", "--out", str(out)])
    data = json.loads((out / "results.json").read_text())
    rows = data["rows"]
    assert len(rows) == 1
    row = rows[0]
    for k in ("robot", "method", "planner", "terrain", "level", "episodes", "success_rate",
              "mean_return"):
        assert k in row
    assert row["planner"] == "mppi" and row["terrain"] == "slope" and row["episodes"] == 2
    assert 0.0 <= row["success_rate"] <= 1.0
    # the Wilson 95 % interval of the cell's success rate (2 episodes: wide)
    ci = wilson(round(row["success_rate"] * 2), 2)
    assert (row["success_ci95_low"], row["success_ci95_high"]) == (ci.low, ci.high)
    assert row["success_ci95_low"] <= row["success_rate"] <= row["success_ci95_high"]
    assert (out / "results.csv").stat().st_size > 0
    assert (out / "success_return.png").stat().st_size > 0
    assert (out / "com_prediction.png").stat().st_size > 0
    # Evaluation physics: every body collides in the solver (--full-contacts default).
    physics = data["metadata"]["physics"]
    assert physics["collide_penalty_bodies"] and physics["collide_termination_bodies"]
    # --no-pushes: pushes off, the rest of the domain randomisation kept
    rand = data["metadata"]["eval_config"]["env"]["randomization"]
    assert data["metadata"]["pushes"] is False and rand["pushes"] is False and rand["enabled"]
    # Provenance: time, devices, versions, the CLI arguments.
    meta = data["metadata"]
    assert meta["command"] == "viploco-eval" and meta["args"]["planner"] == "mppi"
    assert meta["created_utc"] and meta["devices"] and meta["jax_version"]
    # ... the policy (label from its config, the bundle's iteration: 3), the planner's
    # resolved discount (the value head's 0.99^5), the commit and whether it is the paper's
    # protocol (a smoke run is not)
    assert row["method"] == "vip-loco (variational)"
    assert meta["bundle_iteration"] == 3 and meta["policy_feature"] == "h_and_imagined"
    assert meta["planner_discount"] == pytest.approx(0.99 ** 5)
    assert meta["paper_protocol"] is False and meta["git_commit"]
    assert "success_no_fall_rate" in row


def test_eval_errors(smoke_run, tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["--robot", "go1", "--checkpoint", str(tmp_path / "missing"), "--out",
              str(tmp_path / "o")])
    assert e.value.code == 2 and "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["--robot", "cassie", "--checkpoint", str(smoke_run / "policy"), "--out",
              str(tmp_path / "o2")])
    assert e.value.code == 2 and "go1" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["--robot", "go1", "--checkpoint", str(smoke_run / "policy"), "--planner", "mppi",
              "--episodes", "4096", "--mppi.num-samples", "100000", "--out", str(tmp_path / "o3")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "GB" in err and "--no-batch-cells" in err
    with pytest.raises(SystemExit) as e:
        main(["--robot", "go1", "--checkpoint", str(smoke_run / "policy"), "--planner", "mppi",
              "--episodes", "4096", "--mppi.num-samples", "100000", "--no-batch-cells",
              "--out", str(tmp_path / "o4")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "GB" in err and "--no-batch-cells" not in err


def test_terrain_option_defaults_per_preset_and_all_means_all():
    from viploco.cli.eval import resolve_terrains
    from viploco.evaluation.evaluate import DEFAULT_TERRAINS
    from viploco.terrain.types import TerrainType

    assert resolve_terrains(None, smoke=True) == (TerrainType.SLOPE,)
    assert resolve_terrains(None, smoke=False) == DEFAULT_TERRAINS
    assert resolve_terrains("all", smoke=True) == DEFAULT_TERRAINS   # explicit: not narrowed
    assert resolve_terrains("gap", smoke=True) == (TerrainType.GAP,)
    with pytest.raises(ValueError, match="unknown terrain"):
        resolve_terrains("lava", smoke=True)


def test_plan_application_option_takes_the_documented_lowercase_values():
    import tyro

    from viploco.cli.eval import EvalArgs
    from viploco.planning.application import PlanApplication

    assert tyro.cli(EvalArgs, args=[]).plan_application == PlanApplication.RESIDUAL
    parsed = tyro.cli(EvalArgs, args=["--plan-application", "direct"])
    assert parsed.plan_application == PlanApplication.DIRECT


def test_smoke_episodes_are_long_enough_to_succeed():
    """The smoke preset's episodes must let the built-in policy reach the slope's level-0 goal
    from the farthest spawn at the evaluation command; 4 s (the first value) could not."""
    import jax

    from viploco.cli.eval import SMOKE_EPISODE_S, default_checkpoint
    from viploco.env.factory import robot_tile_config
    from viploco.evaluation.evaluate import EvalConfig
    from viploco.robots.spec import load_spec
    from viploco.terrain.tiles import generate
    from viploco.terrain.types import TerrainType
    from viploco.training.export import read_config

    tiles = robot_tile_config(load_spec("go1"),
                              read_config(default_checkpoint("go1")).tiles).tiles
    goal_x = float(generate(TerrainType.SLOPE, 0, jax.random.PRNGKey(0), tiles).goal_x)
    assert goal_x == pytest.approx(1.5 + 2 * 2.5 + 0.5)  # platform, two ramps, margin
    farthest = goal_x + tiles.spawn_xy_noise
    need_s = farthest / EvalConfig.command_vx  # the dataclass default
    assert need_s == pytest.approx(8.0 / 0.6)
    assert need_s < SMOKE_EPISODE_S
