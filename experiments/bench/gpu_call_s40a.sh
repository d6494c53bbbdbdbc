#!/usr/bin/env bash
# GPU call A of session 40: the constraint solver's loop with a fixed trip count
# (--env.physics.solver-fixed-trips, new default in session 40, viploco.env.fixed_solver)
# against MJX's while loop, whose data-dependent exit makes XLA:GPU copy the predicate to the
# host and wait before every trip (3 waits per physics step, 300 per training rollout).
# Session 39's profile had the rollout busy 216 of 243 ms (27 ms idle), the env alone 197 of
# 223 ms. First the whole training iteration (iteration_bench.py, one process, s32a's five
# options), then the env alone on mixed terrain (viploco-bench env, one process per form).
# Prediction (NOTES, session 40): the iteration 0.414 -> 0.398-0.408 s (251-257k env
# steps/s), busy time unchanged within 3 ms; the env alone +4 to +10 % control steps/s.
# Run as: CALL_S=560 timeout 570 bash experiments/bench/gpu_call_s40a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
# Ran in session 40 (03:10 UTC on an H200, 03:28 UTC on an H100 with CALL_S=500 IT_S=380) as
#   written; a record now (tests/test_gpu_calls.py RAN): experiments/results/gpu_2026-12-25_s40/.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-560}
START=$SECONDS
run ${IT_S:-380} python3 experiments/bench/iteration_bench.py --flags "$S32A_FLAGS" \
  --variants default,while_solver --iterations ${ITERS:-8} --trace ${TRACE:-1} \
  --out $OUT/bench/iteration_s40a
for form in fixed while; do
  LEFT=$((CALL_S - (SECONDS - START) - 10))
  [ $LEFT -ge 60 ] || break
  extra=""; [ $form = while ] && extra="--physics.no-solver-fixed-trips"
  run $((LEFT < 100 ? LEFT : 100)) $B env --robot go1 --envs 4096 --steps 40 --repeats 3 \
    --terrain mixed --no-bare $extra --out $OUT/bench/env_go1_mixed_$form.json
done
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
