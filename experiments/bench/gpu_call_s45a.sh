#!/usr/bin/env bash
# GPU call A prepared in session 44 (NOTES "Next GPU session (from session 44)"): why the
# fused dense kernel (viploco.planning.fused_dense) is slow, and the fused step again with
# its weights as jit arguments.
# (1) fused_dense_bench.py: one 521 x 512 -> 512 layer, 64 in sequence. Session 44 inside the
#   planner (H100): 17-88 us per kernel launch, ~20 us for a 512 -> 512 LN layer, ~18 us for
#   a 1-column output. Prediction: xla_raw 3-6 us, xla_ln 8-12 us; kernel_ln 15-25 us and
#   kernel_ln_n1 within 30 % of it (the time does not scale with the work); kernel_raw
#   tells whether the loads and the product or the LayerNorm's extra pass cost it, and
#   pallas_matmul (the documented BlockSpec form) whether the gathered, masked loads do:
#   prediction 4-8 us; pallas_ln_matmul (that form with the LN prologue) whether the
#   prologue does: prediction within 2x of pallas_matmul.
# (2) fused_step_bench.py (weights now jit arguments; session 44 closed over them as
#   constants and its XLA form of the fused step was as slow as the kernels, 267 against
#   171 us): prediction model 165-185 us, fused_xla within -10 to +3 % of it, fused
#   (kernel) 250-290.
# (3) planner_profile.py --variants default,fused_xla,fused: session 44, H200 9.98 / 9.74
#   ms (default / fused_xla), H100 9.51 / 23.2 ms (default / fused, unrolled K loops).
#   Prediction: fused_xla -1 to -4 % against default; fused 15-20 ms.
# Run as: CALL_S=330 timeout 340 bash experiments/bench/gpu_call_s45a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-330}
START=$SECONDS
left() { echo $((CALL_S - (SECONDS - START) - 10)); }
run 90 python3 experiments/bench/fused_dense_bench.py --out $OUT/bench/fused_dense.json
[ $(left) -ge 90 ] && run 90 python3 experiments/bench/fused_step_bench.py \
  --out $OUT/bench/fused_step.json
L=$(left); [ $L -ge 90 ] && run $L python3 experiments/bench/planner_profile.py \
  --variants default,fused_xla,fused --calls 10 --out $OUT/bench/planner_profile
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
