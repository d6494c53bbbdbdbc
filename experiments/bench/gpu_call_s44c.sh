#!/usr/bin/env bash
# GPU call C of session 44: Cassie's env row, the SPD kernel (default) against MJX's solves,
# one process each (session 43 left it unmeasured). Go1 on an H100 in call A: 588.5k against
# 491.1k (+19.8 %). Prediction: +10 to +25 %. Measured (H200): 518.6k against 444.5k,
# +16.7 %.
# Run as: CALL_S=200 timeout 210 bash experiments/bench/gpu_call_s44c.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
ENV="$B env --robot cassie --envs 4096 --steps 40 --repeats 3 --terrain mixed --no-bare"
run 90 $ENV --out $OUT/bench/env_cassie_mixed_default.json
run 90 $ENV --physics.no-unrolled-cholesky --out $OUT/bench/env_cassie_mixed_mjx_cholesky.json
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
