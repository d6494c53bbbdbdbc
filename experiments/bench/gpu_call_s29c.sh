#!/usr/bin/env bash
# GPU call C of session 29 (prepared 2026-12-24, for ~500 s of device time left): MPPI at the
# paper's settings on levels 5-9 of the built-in Go1 policy, 20 episodes per cell, one
# terrain at a time, each kept as soon as it is done. The order is where the no-planner arm
# still succeeds on those levels (CPU, session 28: slope 0.70-1.00, stairs up 0.00-0.80,
# climb 0.05 at level 5, gap / crawl / tilt 0). Cell keys are fold_in(seed, type, level),
# so these are the cells of an all-terrain run.
# Run as: CALL_S=400 timeout 415 bash experiments/bench/gpu_call_s29c.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-415}
START=$SECONDS
go1_policy
for T in slope stairs_up climb gap crawl tilt; do
  LEFT=$((CALL_S - (SECONDS - START) - 5))
  if [ $LEFT -lt 100 ]; then echo "=== $(date +%T) no time left for $T"; break; fi
  run $LEFT python3 -m viploco.cli.eval --robot go1 --preset paper --episodes 20 $CK \
    --planner mppi --terrain $T --levels 5-9 --out /tmp/ev_mppi_${T}_L5_9
  keep_eval /tmp/ev_mppi_${T}_L5_9
done
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
