#!/usr/bin/env bash
# GPU call B of session 40: is training repeatable on a GPU with --deterministic? Two Go1
# runs of the default config (s32a's five options), same seed, 30 iterations each (model
# updates from iteration ~12), one after the other; then their metrics.jsonl compared row by
# row, every key but the timings. Never checked for training before (evaluation: session 38).
# Prediction (NOTES, session 40): all 30 rows identical in every non-timing metric.
# Run as: timeout 400 bash experiments/bench/gpu_call_s40b.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/det_a.jsonl, $OUT/det_b.jsonl and the log.
# Ran in session 40 (03:31 UTC, H100) as written; a record now (tests/test_gpu_calls.py RAN):
#   experiments/results/gpu_2026-12-25_s40/deterministic_call4/.
set -u
source experiments/bench/gpu_setup.sh || exit 1
for r in a b; do
  echo "=== $(date +%T) run $r"
  python3 -m viploco.cli.train --robot go1 --preset quick --iterations ${ITERS:-30} \
    --deterministic --seed 3 --train.checkpoint-every 1000 --no-tensorboard --out /tmp/det_$r \
    $S32A_FLAGS 2>&1 | grep -v -i "import warp\|mujoco_warp" | tr '\r' '\n' | tail -2
  cp /tmp/det_$r/metrics.jsonl $OUT/det_$r.jsonl
done
python3 - <<'PY'
import json, os
out = os.environ["OUT"]
rows = [[json.loads(l) for l in open(f"{out}/det_{r}.jsonl")] for r in "ab"]
skip = lambda k: k.startswith("perf/") or k in ("wall_time", "time")
diff = [(i, k) for i, (x, y) in enumerate(zip(*rows)) for k in x
        if not skip(k) and x[k] != y.get(k)]
print(f"rows {len(rows[0])} / {len(rows[1])}; differing (row, key): {len(diff)}; first: {diff[:8]}")
PY
echo "=== $(date +%T) done"
