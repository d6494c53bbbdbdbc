#!/usr/bin/env bash
# Next GPU session, call A (prepared 2026-12-16): the paper protocol WITH the planner, first
# half, and the planner's default-precision latency row.
#   - built-in Go1 policy, paper MPPI settings (M 500), 20 episodes per cell, full-contact
#     physics, six terrains x levels 0-4: 600 parallel robots. Expected ~1.1 s per planner
#     call at TF32 (1024 robots took 1.86 s on the H100) x 200 calls per 20 s episode, plus
#     compilation: ~5-6 min. Cell keys are fold_in(seed, type, level), so call B's levels 5-9
#     complete the protocol exactly.
#   - planner_profile.py, 1 robot: default (the same-card default row that call s5a
#     lacked), step noise drawn in the chain (the planner before session 7), bf16 with
#     scoring after the rollout; each with its HLO kernel census and a device trace of 10
#     control steps; then default and bf16_after again with CUDA graphs for whole while
#     loops ($CMDBUF, session 10). (Session 10 cut the after-only and bf16-only variants
#     to make room for the CUDA-graph rows: session 5 measured bf16 on the H200.)
#   Cheap, certain steps first; the evaluation gets the rest of the call.
# Run as: timeout 580 bash experiments/bench/gpu_call_s6a.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
# Budget: a fresh machine took ~6 min to start and receive the tree on 2026-12-16.
set -u
source experiments/bench/gpu_setup.sh || exit 1
E="python3 -m viploco.cli.eval --robot go1 --preset paper --episodes 20"
# CALL_S: the seconds this command may run (default 575); when the session's device time is
# short, pass less (CALL_S=400 timeout 405 bash ...) and the evaluation covers fewer levels.
CALL_S=${CALL_S:-575}
START=$SECONDS
# planner, 1 robot: the five variants above in one process, each with its kernel census and
# device trace
run 110 python3 experiments/bench/planner_profile.py --robot go1 --calls 10 --variants default,keys_in_chain,bf16_after --out $OUT/bench/profile
XLA_FLAGS="$CMDBUF" run 80 python3 experiments/bench/planner_profile.py --robot go1 --calls 10 \
  --variants default,bf16_after --out $OUT/bench/profile_cmdbuf
# the evaluation gets what is left: as many levels as fit (mppi_levels, gpu_setup.sh)
LEFT=$((CALL_S - (SECONDS - START) - 25))
L=$(mppi_levels $LEFT)
echo "=== $LEFT s left for the evaluation: levels $L"
run $LEFT $E --planner mppi --levels $L --out /tmp/ev_mppi_L$L
keep_eval /tmp/ev_mppi_L$L
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
