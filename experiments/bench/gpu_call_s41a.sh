#!/usr/bin/env bash
# GPU call A prepared in session 40 (for the next session): (1) which part of the internal
# model's update is not repeatable under --deterministic, (2) where the H100 rollout's idle
# time goes now that the solver's loop has a fixed trip count.
# (1) experiments/bench/update_repeat.py: one update's loss and gradient, 3 repeats in one
#   process from one compiled program, compared leaf by leaf with the first; with and
#   without --deterministic (one process each). Session 40's two training runs under
#   --deterministic differed from the first model update on (1e-7 to 4e-4 relative).
#   Prediction (NOTES, session 40): without the flag, most gradient leaves differ; with it,
#   the forward's loss metrics are identical and a few leaves differ, of one kind of layer
#   (a scatter-add's or a convolution's gradient).
# (2) iteration_bench.py --phases 3 --trace 1 (the default only). Session 39 (MJX's loop):
#   rollout busy 215.9 of 242.5 ms, env alone 197.4 of 223.2 ms. Prediction: idle per rollout
#   20-27 ms still (the fixed loop did not move the H100 iteration in session 40).
# Run as: CALL_S=560 timeout 570 bash experiments/bench/gpu_call_s41a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-560}
START=$SECONDS
run 120 python3 experiments/bench/update_repeat.py --deterministic --out $OUT/bench/repeat_det
run 100 python3 experiments/bench/update_repeat.py --out $OUT/bench/repeat_default
LEFT=$((CALL_S - (SECONDS - START) - 10))
if [ $LEFT -ge 200 ]; then
  run $LEFT python3 experiments/bench/iteration_bench.py --flags "$S32A_FLAGS" \
    --variants default --iterations 8 --phases 3 --trace 1 --out $OUT/bench/iteration_phases_s41a
fi
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
