#!/usr/bin/env bash
# GPU call A prepared in session 40 (for the next session): (1) PPO's update with bf16 matrix
# products (--ppo.matmul-precision bf16, an option since session 40) against the default,
# (2) which part of the internal model's update is not repeatable under --deterministic.
# (1) iteration_bench.py --variants default,ppo_bf16 (one process; s32a's five options).
#   Session 39's profile: PPO busy 36.8 ms per iteration, its GEMMs ~11 ms of it (TF32).
#   Prediction (NOTES, session 40): ppo_bf16 -3 to -6 ms per iteration (only the GEMMs'
#   tensor-core time halves; the loss's elementwise work and the optimizer stay). The rows'
#   s_per_iteration_back_to_back (new: no host wait between iterations, as the run-ahead
#   trainer runs them) 2-8 ms below s_per_iteration.
# (2) experiments/bench/update_repeat.py: one update's loss and gradient, 3 repeats in one
#   process from one compiled program, compared leaf by leaf with the first; with and
#   without --deterministic (one process each). Session 40's two training runs under
#   --deterministic differed from the first model update on (1e-7 to 4e-4 relative).
#   Prediction: without the flag, most gradient leaves differ; with it, the loss metrics
#   (the forward) are identical and a few leaves differ, of one kind of layer (a
#   scatter-add's or a convolution's gradient).
# Run as: CALL_S=560 timeout 570 bash experiments/bench/gpu_call_s41a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-560}
START=$SECONDS
run ${IT_S:-360} python3 experiments/bench/iteration_bench.py --flags "$S32A_FLAGS" \
  --variants default,ppo_bf16 --iterations ${ITERS:-8} --trace 1 --out $OUT/bench/iteration_s41a
LEFT=$((CALL_S - (SECONDS - START) - 10))
[ $LEFT -ge 90 ] && run $((LEFT < 120 ? LEFT : 120)) python3 experiments/bench/update_repeat.py \
  --deterministic --out $OUT/bench/repeat_det
LEFT=$((CALL_S - (SECONDS - START) - 10))
[ $LEFT -ge 60 ] && run $LEFT python3 experiments/bench/update_repeat.py --out $OUT/bench/repeat_default
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
