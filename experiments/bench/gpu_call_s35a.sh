#!/usr/bin/env bash
# Ran in session 35 (H200, code 69e9db0): item 1 whole, item 2's default row only (the call's
# limit stopped the second variant). The split option is gone since; kept as the record.
# GPU call A of session 35 (prepared 2026-12-24): two levers on the internal-model update
# and where the training iteration's time goes.
# 1. model_update_bench.py, paper sizes, 16 x 64, one process: remat_dots (the default),
#    split (--model.chain-split-embedding: the embedding's share of p^z's and p^x's first
#    layers computed before the chain), unroll4 (--model.chain-unroll 4) and both; 2
#    updates profiled each (the memcpy kernels attributed to HLO instructions through the
#    profiler's "XLA Ops" line); the optimised HLO of every variant kept.
# 2. iteration_bench.py with s32a's five options: default against split_unroll4 (or the
#    variant named in ITER_VARIANT), 10 timed iterations each, 2 traced (top_kernels).
# Run as: CALL_S=330 timeout 340 bash experiments/bench/gpu_call_s35a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-330}
START=$SECONDS
run 130 python3 experiments/bench/model_update_bench.py --repeats 10 --profile 2 --save-hlo \
  --variants remat_dots,split,unroll4,split_unroll4 --out $OUT/bench/mu_s35
FIVE="--model.x-stop-gradient --model.estimator-zero-init --model.estimator-nominal-bias \
--model.com-loss-normalized --model.prior-semi-implicit"
LEFT=$((CALL_S - (SECONDS - START) - 10))
run $LEFT python3 experiments/bench/iteration_bench.py --flags "$FIVE" \
  --variants default,${ITER_VARIANT:-split_unroll4} --iterations 10 --trace 2 \
  --out $OUT/bench/iteration_s35
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
