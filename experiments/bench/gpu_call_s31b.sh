#!/usr/bin/env bash
# GPU call B of session 31 (prepared 2026-12-24), right after s31a on the same warm machine:
# session 30's first planned call, the Go1 training with the semi-implicit prior
# (gpu_call_s10t.sh with the four recommended x options and --model.prior-semi-implicit),
# with the chain's remat set from s31a's 16 x 64 rows (/tmp/s31a/mu_16x64.json): the
# fastest variant if it is at least 5 % faster than after_scan, else none. It only moves
# work between the forward and backward chains (same values and gradients; test in
# tests/model/test_rssm.py), so the learning curve compares with session 28's run.
# Run as: CALL_S=575 timeout 590 bash experiments/bench/gpu_call_s31b.sh 2>&1 | tee $OUT/log.txt
# (carry .whl).
set -u
REMAT=$(python3 - <<'PY' 2>/dev/null || echo none
import json
rows = {r["variant"]: r["ms_per_update"] for r in json.load(open("/tmp/s31a/mu_16x64.json"))["rows"]}
best = min(rows, key=rows.get)
names = {"remat_dots": "dots", "remat_nothing": "nothing"}
print(names[best] if best in names and rows[best] <= 0.95 * rows["after_scan"] else "none")
PY
)
echo "=== chain remat: $REMAT"
export TRAIN_FLAGS="--model.x-stop-gradient --model.estimator-zero-init --model.estimator-nominal-bias --model.com-loss-normalized --model.prior-semi-implicit --model.chain-remat ${REMAT:-none}"
bash experiments/bench/gpu_call_s10t.sh
