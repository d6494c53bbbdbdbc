#!/usr/bin/env bash
# GPU call B of session 39: the update chain's parameter gradients after the backward chain
# (--model.chain-param-grads batched, new in session 39) against the default (in the chain),
# first the whole training iteration (iteration_bench.py, one process, s32a's five options),
# then one update alone (model_update_bench.py, one process) with the time left.
# Session 39's profile (call A) had the 10 updates at 172 ms busy of 184 ms, 6,339 kernels
# per update, none above 5 % of the time: the batch-16 chain's kernel count bounds it. Each
# backward step computes 7 weight-gradient products (16-row outer products of up to
# 1536 x 1024) and adds them and the LayerNorm/bias gradients to running sums; batched,
# these become one product each over the 1,024 rows after the chain.
# Prediction (NOTES, session 39): one update 17-19 -> 12-15 ms (-20 to -35 %); the iteration
# 0.457 -> 0.40-0.43 s (238-256k env steps/s).
# Run as: CALL_S=560 timeout 570 bash experiments/bench/gpu_call_s39b.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
# Ran in session 39 (01:32-01:38 UTC, H100) as written, while IN_CHAIN was the default; a
#   record now (tests/test_gpu_calls.py RAN): experiments/results/gpu_h100_2026-12-25_s39/.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-560}
START=$SECONDS
run ${IT_S:-400} python3 experiments/bench/iteration_bench.py --flags "$S32A_FLAGS" \
  --variants default,batched --iterations ${ITERS:-8} --trace ${TRACE:-1} --out $OUT/bench/iteration_s39b
LEFT=$((CALL_S - (SECONDS - START) - 10))
if [ $LEFT -ge 90 ]; then
  run $LEFT python3 experiments/bench/model_update_bench.py --repeats 10 \
    --variants unroll4,batched --out $OUT/bench/mu_s39b
fi
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
