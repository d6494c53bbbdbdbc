"""experiments/bench/model_update_bench.py: attributing kernels to the HLO instructions of
the profiler's "XLA Ops" line, on hand-made trace events."""

import importlib.util
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "experiments" / "bench"
sys.path.insert(0, str(BENCH))
_spec = importlib.util.spec_from_file_location("model_update_bench",
                                               BENCH / "model_update_bench.py")
mub = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mub)
sys.path.remove(str(BENCH))


def _e(tid, ts, dur, name, **args):
    return {"pid": 1, "tid": tid, "ts": ts, "dur": dur, "ph": "X", "name": name, "args": args}


def test_kernels_are_attributed_to_the_op_that_holds_their_start():
    threads = {(1, 7): "/device:GPU:0 / Stream #7(Compute)",
               (1, 8): "/device:GPU:0 / XLA Ops"}
    # ops: copy.1 over [0, 10) us, dus.2 over [20, 30), copy.1 again over [40, 50)
    events = [_e(8, 0, 10, "copy.1"), _e(8, 20, 10, "dus.2"), _e(8, 40, 10, "copy.1")]
    kernels = [_e(7, 1, 2, "memcpy32_post", correlation_id=5), _e(7, 21, 2, "memcpy32_post"),
               _e(7, 45, 2, "memcpy32_post"), _e(7, 33, 2, "memcpy32_post")]  # 33: no op
    r = mub.ops_of_kernels(events + kernels, threads, kernels, calls=2)
    assert r["kernels_per_call"] == 2.0 and r["op_events"] == 3
    assert r["by_op"] == [{"op": "copy.1", "per_call": 1.0}, {"op": "dus.2", "per_call": 0.5},
                          {"op": "(no op)", "per_call": 0.5}]
    assert r["first_args"] == {"correlation_id": 5}
    assert mub.ops_of_kernels(events, threads, [], calls=1)["by_op"] == []


def test_chain_trips_count_unrolled_iterations():
    assert mub.chain_trips(64, 1) == 64 and mub.chain_trips(64, 4) == 16
    assert mub.chain_trips(6, 4) == 1  # lax.scan runs the remaining 2 steps after the loop
    assert mub.VARIANTS["unroll8"].chain_unroll == 8
    assert mub.VARIANTS["remat_dots"].chain_unroll is None  # the config's
    assert mub.VARIANTS["in_scan"].chain_unroll == 1  # the bench's own one-step scans
