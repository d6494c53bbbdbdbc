#!/usr/bin/env bash
# GPU call C of session 45 (NOTES "Session 45"): smaller tiles for the fused dense kernel.
# s45b (H200) found the kernel latency-bound per K trip (~0.45 us a trip, with or without
# the loads one trip ahead; kernel_ln_n1, 17 programs, 15.2 us), and the best LN tiling
# the one with the most programs: 16x64x64w4 12.0 us against 18.9 at 32x64x32 (xla_ln's
# product alone 7.9, its layer 14.3 us of device time).
# (1) fused_dense_bench.py with smaller / more tiles. Prediction: 16x32x64w4 <= 11 us, the
#   BK=128 tiles within 15 % of BK=64 (fewer trips, but more registers per trip).
# (2) planner_profile.py default and fused / fused_bf16 at 16x64x64w4 and
#   16x32x64w4. s45b: default 9.21, fused_xla 8.89, fused (32x64x32) 16.24, fused_bf16
#   12.76 ms. Prediction: fused@16x64x64w4 10-13 ms, fused_bf16 at the better tiling
#   8-11 ms: at best even with XLA's, not the 2 ms goal.
# PLANNER_TILINGS (default 16x64x64w4,16x32x64w4): the planner's fused tilings.
# Run as: CALL_S=270 timeout 280 bash experiments/bench/gpu_call_s45c.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-270}
START=$SECONDS
left() { echo $((CALL_S - (SECONDS - START) - 10)); }
run 90 python3 experiments/bench/fused_dense_bench.py \
  --tilings 16x64x64w4,16x32x64w4,16x32x32w4,16x64x128w4,16x32x128w4 \
  --out $OUT/bench/fused_dense.json
L=$(left); [ $L -ge 90 ] && run $L python3 experiments/bench/planner_profile.py \
  --variants default --fused-tilings ${PLANNER_TILINGS:-16x64x64w4,16x32x64w4} --fused-bf16 \
  --calls 10 --out $OUT/bench/planner_profile
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
