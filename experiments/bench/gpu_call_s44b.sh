#!/usr/bin/env bash
# GPU call B of session 44: the planner's model step in fused kernels
# (viploco.planning.fused_model) against the model's own XLA step, on one card.
# (1) fused_step_bench.py: a 64-step chain on 521 rows (one MPPI iteration's candidates),
#   paper sizes; the default tiling (32x64x32, 4 warps, 2 stages, K loops unrolled) and
#   others. Second run (after the first, rolled one measured 272 us fused against 185 us):
#   prediction, unrolled 60-120 us per step. Measured: 383 us (rolled 375): each kernel
#   costs ~0.7 us per K-loop trip whatever its tiling. Third run: K chunks of 128 (4x fewer
#   trips); prediction 2.5-3x faster kernels, ~130-150 us per step; and fused_xla (the
#   fused arithmetic, shared layers, as XLA ops): prediction 140-160 us (model 172).
#   Floor, written before: the model's step is ~41 kernels, ~170 us (session 30's H200
#   trace); the fused one is 9 Pallas + ~5 XLA kernels. Prediction: model 150-180 us per
#   step, fused 50-80 us; differences from the model's step within 1e-3 (TF32 both).
# (2) planner_profile.py --variants default,fused_xla (first two runs: default,fused): one control step at the paper's settings
#   (72 -> 64 sequential model steps with the policy trajectories in one scan, both
#   variants). Session 38 (H100): 11.5 ms. Prediction: default 10.0-11.0 ms, fused 4-6 ms,
#   kernels per control step ~3,200 -> ~1,100.
# Run as: CALL_S=400 timeout 410 bash experiments/bench/gpu_call_s44b.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-400}
START=$SECONDS
left() { echo $((CALL_S - (SECONDS - START) - 10)); }
run 200 python3 experiments/bench/fused_step_bench.py \
  --blocks ${BLOCKS:-32x64x128w4s1u0,16x64x128w4s1u0,32x32x128w4s1u0,32x64x128w8s1u0} \
  --out $OUT/bench/fused_step.json
L=$(left); [ $L -ge 90 ] && run $L python3 experiments/bench/planner_profile.py \
  --variants ${VARIANTS:-default,fused_xla} --calls 10 --out $OUT/bench/planner_profile
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
