#!/usr/bin/env bash
# Next GPU session, call B (prepared 2026-12-16): the paper protocol WITH the planner, second
# half (levels 5-9, 600 robots, ~5-6 min), then the planner profile with CUDA graphs for
# whole while loops ($CMDBUF, session 10), against call A's default profile on the same
# warm machine.
# Run as: timeout 580 bash experiments/bench/gpu_call_s6b.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
set -u
source experiments/bench/gpu_setup.sh || exit 1
E="python3 -m viploco.cli.eval --robot go1 --preset paper --episodes 20"
run 430 $E --planner mppi --levels 5-9 --out /tmp/ev_mppi_L5-9; keep_eval /tmp/ev_mppi_L5-9
XLA_FLAGS="$CMDBUF" run 110 python3 experiments/bench/planner_profile.py --robot go1 --calls 10 \
  --variants default,bf16_after --out $OUT/bench/profile_cmdbuf
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
