#!/usr/bin/env bash
# GPU call B of session 45 (NOTES "Session 45"): the fused dense kernel with its K chunks'
# loads issued one trip ahead (fused_dense.PREFETCH, new) against loads in the trip that
# uses them (session 44's kernel), per layer from the device trace, in the chain, and in
# the planner (whose "fused" row in s45a was the XLA form: it now checks the program).
# (1) fused_dense_bench.py, one 521 x 512 -> 512 layer (device us per layer, main kernel).
#   s45a's wall times (each incl. the fori_loop's host round trip): xla_raw 20.2, xla_ln
#   18.6, kernel_raw 20.8, kernel_ln 29.2, kernel_ln_n1 26.9, pallas_matmul 27.5.
#   Hypothesis: loads that pass through a prologue are not pipelined, so each K trip waits
#   for its load. Prediction (device us): xla_raw 3-6, xla_ln 6-10 (3 kernels);
#   kernel_raw ~ kernel_raw_in_trip (RAW loads feed dot directly) within 20 %;
#   kernel_ln_in_trip 10-16; kernel_ln (prefetch) 4-8, i.e. <= 0.6 x in_trip.
#   kernel_ln_bf16 (bf16 operands): 0.6-0.9 x kernel_ln. Tilings of the LN kernel: within 30 % of each other unless one spills.
# (2) fused_step_bench.py: s45a model 167.2, fused 273.0 us/step (H200). Prediction:
#   fused_in_trip 250-290, fused (prefetch) 120-180, model 160-185.
# (3) planner_profile.py default,fused,fused_in_trip,fused_bf16,fused_xla: s45a default
#   9.92 ms (H200). Prediction: fused 6-9 ms if (1) holds; fused_in_trip 15-20;
#   fused_bf16 0.8-0.95 x fused.
# Run as: CALL_S=380 timeout 390 bash experiments/bench/gpu_call_s45b.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-380}
START=$SECONDS
left() { echo $((CALL_S - (SECONDS - START) - 10)); }
run 100 python3 experiments/bench/fused_dense_bench.py \
  --tilings 64x64x32w4,32x128x32w4,16x64x64w4,32x64x64w4,64x128x32w8 \
  --out $OUT/bench/fused_dense.json
[ $(left) -ge 90 ] && run 90 python3 experiments/bench/fused_step_bench.py \
  --out $OUT/bench/fused_step.json
L=$(left); [ $L -ge 90 ] && run $L python3 experiments/bench/planner_profile.py \
  --variants default,fused,fused_in_trip,fused_bf16,fused_xla --calls 10 --out $OUT/bench/planner_profile
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
