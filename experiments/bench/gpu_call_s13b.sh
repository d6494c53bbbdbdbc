#!/usr/bin/env bash
# Short GPU call of session 13 (prepared 2026-12-17, for < 700 s of device time left): the
# internal-model update A/B (model_update_bench.py, paper sizes, 16 x 64), then the planner
# profile (planner_profile.py: default and scoring after the rollout, then the default with
# CUDA graphs for whole while loops).
# Run as: timeout 290 bash experiments/bench/gpu_call_s13b.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
set -u
source experiments/bench/gpu_setup.sh || exit 1
run 120 python3 experiments/bench/model_update_bench.py --variants after_scan,in_scan --repeats 10 --out $OUT/bench/model_update
run 95 python3 experiments/bench/planner_profile.py --robot go1 --calls 10 --variants default,after --out $OUT/bench/profile
XLA_FLAGS="$CMDBUF" run 60 python3 experiments/bench/planner_profile.py --robot go1 --calls 10 \
  --variants default --out $OUT/bench/profile_cmdbuf
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
