#!/usr/bin/env bash
# GPU call A of session 36 (prepared 2026-12-24 in session 35): the training iteration with
# the update's chain unrolled 4 steps per loop iteration (the default since session 35)
# against the form before (--model.chain-unroll 1), s32a's five options, one process
# (iteration_bench.py: 10 timed iterations each, 2 traced for top_kernels). Session 35
# measured one update 23.0 -> 19.4 ms on an H200 (model_update_bench.py) but ran out of
# time for this iteration pair.
# Then, with the time left, one update at unroll 1, 4, 8 and 16 (model_update_bench.py, one
# process): do more steps per loop iteration remove more of the ~3.7 ms per update that the
# device sat idle at unroll 4 (wall 19.4 ms, busy 15.7)?
# Run as: CALL_S=460 timeout 470 bash experiments/bench/gpu_call_s36a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
# Ran in session 36 (20:17 UTC, H200) as IT_S=300 ITERS=8 TRACE=1 CALL_S=310 timeout 320 ...:
#   the default row only (its unroll1 variant was cut by the 300 s; timed in a second process);
#   experiments/results/gpu_h200_2026-12-24_s36/. A record now (tests/test_gpu_calls.py RAN).
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-460}
START=$SECONDS
run ${IT_S:-330} python3 experiments/bench/iteration_bench.py --flags "$S32A_FLAGS" \
  --variants default,unroll1 --iterations ${ITERS:-10} --trace ${TRACE:-2} --out $OUT/bench/iteration_s36
LEFT=$((CALL_S - (SECONDS - START) - 10))
if [ $LEFT -ge 100 ]; then
  run $LEFT python3 experiments/bench/model_update_bench.py --repeats 10 --profile 2 \
    --variants unroll1,unroll4,unroll8,unroll16 --out $OUT/bench/mu_s36
fi
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
