#!/usr/bin/env bash
# Next GPU session, call B (prepared 2026-12-16): the paper protocol WITH the planner, second
# half (levels 5-9, 600 robots, ~5-6 min), then the planner's bf16 row on the same card as
# call A's default row.
# Run as: timeout 580 bash experiments/bench/gpu_call_s6b.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
set -u
source experiments/bench/gpu_setup.sh || exit 1
E="python3 -m viploco.cli.eval --robot go1 --preset paper --episodes 20"
run 430 $E --planner mppi --levels 5-9 --out /tmp/ev_mppi_L5-9; keep_eval /tmp/ev_mppi_L5-9
run 110 $B planner --robot go1 --robots 1 --repeats 5 --mppi.matmul-precision bf16 \
  --out $OUT/bench/planner_1_bf16.json
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
