"""experiments/bench/iteration_bench.py: the per-stream busy time and overlap of a profile,
on hand-made kernel events (two stream lines, one interval shared)."""

import importlib.util
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "experiments" / "bench"
sys.path.insert(0, str(BENCH))
_spec = importlib.util.spec_from_file_location("iteration_bench", BENCH / "iteration_bench.py")
ib = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ib)
sys.path.remove(str(BENCH))


def _k(tid, ts, dur):
    return {"pid": 1, "tid": tid, "ts": ts, "dur": dur, "ph": "X", "name": "k"}


def test_busy_per_stream_and_overlap_by_hand():
    threads = {(1, 7): "/device:GPU:0 / Stream #7", (1, 9): "/device:GPU:0 / Stream #9"}
    # stream 7 busy [0, 100) and [150, 200) us; stream 9 busy [80, 180) us; 2 iterations
    kernels = [_k(7, 0, 100), _k(7, 150, 50), _k(9, 80, 100)]
    r = ib.stream_overlap(kernels, threads, iterations=2)
    assert r["busy_ms_by_stream"] == {"/device:GPU:0 / Stream #7": 0.075,
                                      "/device:GPU:0 / Stream #9": 0.05}
    assert r["busy_ms"] == 0.1                    # union [0, 200) us over 2 iterations
    assert abs(r["overlap_ms"] - 0.025) < 1e-12   # [80, 100) and [150, 180): 50 us / 2
    assert r["kernels_by_stream"] == {"/device:GPU:0 / Stream #7": 1.0,
                                      "/device:GPU:0 / Stream #9": 0.5}


def test_top_kernels_sum_per_iteration():
    kernels = [_k(7, 0, 100) | {"name": "a"}, _k(7, 200, 300) | {"name": "b"},
               _k(9, 0, 100) | {"name": "a"}]
    assert ib.top_kernels(kernels, iterations=2) == [["b", 0.5, 0.15], ["a", 1.0, 0.1]]


def test_variants_are_checked():
    assert ib.parse_args(["--variants", "default,updates5"]).variants == ["default", "updates5"]


def test_phases_compose_and_the_env_replay_is_the_rollouts_env():
    """The env replayed alone with the rollout's actions ends where the rollout's env did
    (bit for bit), so rollout − env_replay is the actor and the model in the loop; and
    ``time_phases`` times every phase (smoke config, CPU)."""
    import jax
    import numpy as np

    from viploco.cli.train import parse_args
    from viploco.training.trainer import Trainer

    tr = Trainer(parse_args(["--preset", "smoke"]).experiment)
    ts = tr.init(jax.random.PRNGKey(0))
    ro = jax.jit(tr.rollout)(ts, jax.random.PRNGKey(3))
    replayed = jax.jit(lambda s, a: ib.env_replay(tr, s, a))(ts.env, ro.steps["action"])
    for a, b in zip(jax.tree.leaves(replayed), jax.tree.leaves(ro.env), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the rollout moved the envs (the comparison above is not between two copies of ts.env)
    assert not np.array_equal(np.asarray(ro.env.info.step), np.asarray(ts.env.info.step))
    r = ib.time_phases(tr, ts, repeats=1, trace=1)
    for name in ("rollout", "env_replay", "policy_update", "model_update"):
        assert r[f"phase_{name}_s"] > 0 and r[f"phase_{name}_first_s"] > 0
        # the CPU has no device events: the profile runs, and finds nothing to attribute
        assert r[f"phase_{name}_busy_ms"] == 0 and r[f"phase_{name}_top_kernels"] == []
    assert r["phases_sum_s"] == (r["phase_rollout_s"] + r["phase_policy_update_s"]
                                 + r["phase_model_update_s"])
