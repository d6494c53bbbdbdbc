#!/usr/bin/env bash
# GPU call E of session 16 (prepared 2026-12-18): the paper protocol on the policy that
# gpu_call_s10t.sh has just trained on this warm machine (/tmp/run_go1/policy; the built-in
# Go1 policy when that folder is missing, and the log says which): with MPPI at the paper's
# settings, levels 0-4 (600 robots; levels 0-2 or fewer when the call is short), after
# the same levels without the planner; then without the planner levels 5-9 if time remains
# (the no-planner half also runs on a CPU: 20 min for levels 0-9). Cell keys are
# fold_in(seed, type, level), so a later call with --levels 5-9 on the same policy
# completes the protocol exactly.
# Run as: timeout 580 bash experiments/bench/gpu_call_s16e.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
# CALL_S: the seconds this command may run (default 575); with less, MPPI covers fewer levels.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-575}
START=$SECONDS
go1_policy
E="python3 -m viploco.cli.eval --robot go1 --preset paper --episodes 20 $CK"
# Both arms on the same levels first: session 26 ran MPPI first and the call ended before
# the no-planner arm's first row, which left the paper's comparison unmeasured. The
# no-planner arm on levels 0-4 (600 robots, mostly compile) gets at most 150 s.
run 150 $E --planner none --levels 0-4 --out /tmp/ev_none_L0-4
keep_eval /tmp/ev_none_L0-4
LEFT=$((CALL_S - (SECONDS - START) - 25))
L=$(mppi_levels $LEFT)
echo "=== $LEFT s left for the evaluation with MPPI: levels $L"
run $LEFT $E --planner mppi --levels $L --out /tmp/ev_mppi_L$L
keep_eval /tmp/ev_mppi_L$L
LEFT=$((CALL_S - (SECONDS - START) - 15))
if [ $LEFT -ge 60 ]; then
  run $LEFT $E --planner none --levels 5-9 --out /tmp/ev_none_L5-9
  keep_eval /tmp/ev_none_L5-9
fi
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
