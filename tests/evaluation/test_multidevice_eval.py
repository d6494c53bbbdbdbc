"""The evaluation rollout split over 2 (forced) CPU devices: the envs' carry sharded along
the env axis, and the same per-episode results as the one-device rollout. Runs in a
subprocess so the main pytest process keeps one device. Slow (two compiles of a rollout)."""

import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import contextlib, importlib, io
    import jax, numpy as np
    from viploco.env.config import EnvConfig, RandomizationConfig
    from viploco.env.factory import build_env
    # the module (the package's 'evaluate' attribute is the function of that name)
    ev = importlib.import_module("viploco.evaluation.evaluate")
    from viploco.evaluation.controller import scripted_controller
    from viploco.terrain.types import TerrainType

    assert jax.device_count() == 2, jax.devices()
    cfg = ev.EvalConfig(terrains=(TerrainType.CLIMB,), levels=(1, 8), episodes=2,
                        env=EnvConfig(episode_length_s=1.0,
                                      randomization=RandomizationConfig(enabled=False)))
    env = build_env("go1", terrain="climb", cfg=cfg.env_config(), curriculum=False)
    # the nominal pose: the robots stand. (A violent scripted gait makes the contact dynamics
    # chaotic: the two programs' float rounding, 1e-9 after 5 steps, then grows to cm.)
    ctrl = scripted_controller(np.zeros(env.action_size), horizon=2)
    cells = [(TerrainType.CLIMB, 1), (TerrainType.CLIMB, 8)]

    sharded = ev.GridRunner(env, ctrl, len(cells), cfg.episodes, record=True)
    assert sharded.mesh is not None and sharded.mesh.devices.size == 2
    carry, _ = ev._run_start(sharded, *sharded._args(cells, cfg.seed))
    q = carry[0].data.qpos
    assert len(q.sharding.device_set) == 2 and not q.sharding.is_fully_replicated, q.sharding
    assert carry[1].sharding.is_fully_replicated  # the scripted step counter: no env axis
    carry, _ = ev._run_chunk(sharded, carry, np.int32(0))
    q = carry[0].data.qpos
    assert len(q.sharding.device_set) == 2 and not q.sharding.is_fully_replicated, q.sharding
    res2 = sharded(cells, cfg.seed)

    batch_mesh = ev._batch_mesh
    ev._batch_mesh = lambda batch: None  # the same rollout on one device
    single = ev.GridRunner(env, ctrl, len(cells), cfg.episodes, record=True)
    assert single.mesh is None and single != sharded  # no shared compilation
    res1 = single(cells, cfg.seed)
    # Same per-env dynamics: the first steps agree to float rounding. Later the landing's
    # contact dynamics amplify any rounding difference (a 1e-6 change of qpos at the start
    # grows to ~1 cm within 20 steps on one device too), so later states and the distance
    # agree to ~1 cm only (5.8 mm apart on the level-1 cell with jax 0.9.2, at commit
    # 6bc75b8 and after), while the discrete outcomes and the returns agree as on one device.
    for a, b in zip(res2, res1, strict=True):
        for k in ("success", "terminated", "truncated", "running", "length", "goal_x"):
            np.testing.assert_array_equal(a.per_episode[k], b.per_episode[k], err_msg=k)
        np.testing.assert_allclose(a.per_episode["episode_return"],
                                   b.per_episode["episode_return"], atol=1e-4)
        np.testing.assert_allclose(a.per_episode["distance"], b.per_episode["distance"],
                                   atol=1e-2)
        np.testing.assert_allclose(a.trace.qpos[:6], b.trace.qpos[:6], atol=1e-6)
        jax.tree.map(np.testing.assert_array_equal, a.trace.terrain, b.trace.terrain)

    # a batch that does not divide runs on one device and says how to use both
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert ev.eval_devices(3) == 1 and ev.eval_devices(4) == 2
        assert batch_mesh(3) is None
    assert "not a multiple of 2" in err.getvalue(), err.getvalue()
    print("OK", [r.mean_return for r in res1])
""")


@pytest.mark.slow
def test_evaluation_runs_sharded_over_two_devices():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                         text=True, timeout=1500, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OK" in out.stdout, out.stdout[-2000:]
