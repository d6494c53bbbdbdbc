#!/usr/bin/env bash
# GPU call B of session 29 (prepared 2026-12-24). Two parts:
# 1. Issue 4's and issue 5's latency levers, never measured on a GPU (sessions 10-14):
#    - one internal-model update (model_update_bench.py, paper sizes) at 16 x 64;
#    - the same with CUDA graphs for whole while loops ($CMDBUF);
#    - 32 x 32 instead (the same sequence steps in half the chain);
#    - the planner profile (one robot), default against $CMDBUF.
# 2. The trust region on the planner's applied action (--mppi.max-correction 0.1) on the
#    built-in Go1 policy, paper planner settings, 20 episodes per cell. Levels 0-k fit the
#    time left (at most 0-2).
# Run as: CALL_S=560 timeout 575 bash experiments/bench/gpu_call_s29b.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-575}
START=$SECONDS
M="python3 experiments/bench/model_update_bench.py --variants after_scan --repeats 10"
run 70 $M --out $OUT/bench/model_update
XLA_FLAGS="$CMDBUF" run 70 $M --out $OUT/bench/model_update_cmdbuf
run 70 $M --sequences 32 --seq-len 32 --out $OUT/bench/model_update_32x32
P="python3 experiments/bench/planner_profile.py --robot go1 --calls 10 --variants default"
run 70 $P --out $OUT/bench/profile
XLA_FLAGS="$CMDBUF" run 70 $P --out $OUT/bench/profile_cmdbuf
go1_policy
LEFT=$((CALL_S - (SECONDS - START) - 15))
L=$(mppi_levels $LEFT); [ "$L" = 0-4 ] && L=0-2
if [ $LEFT -ge 150 ]; then
  run $LEFT python3 -m viploco.cli.eval --robot go1 --preset paper --episodes 20 $CK \
    --planner mppi --mppi.max-correction 0.1 --levels $L --out /tmp/ev_mppi_tr0.1_L${L/-/_}
  keep_eval /tmp/ev_mppi_tr0.1_L${L/-/_}
else echo "=== $(date +%T) no time left for the trust-region arm"; fi
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
