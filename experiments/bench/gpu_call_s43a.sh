#!/usr/bin/env bash
# GPU call A prepared in session 42 (run it after the 10-minute training with the option,
# NOTES "Next GPU session (from session 42)"): the tiled SPD kernel's tiling, and the
# same-machine baselines that session 42's call B had no budget for.
# (1) spd_solve_bench.py, 4,096 systems of n = 18, seven forms (--tiles) beside the
#   default 2x2 (ENVS x NUM_WARPS). Session 42 (H100): 2x2 51.8 us, 4x4 61.3, 8x8 97.6, the
#   per-system XLA ops 46.6, MJX's cuSOLVER + cuBLAS 116. Fewer warps per program did better
#   (each column step's layout changes cross fewer warps). The "s" forms pick the factor's
#   row by a second masked sum instead of a layout change (row_by_sum); the "g" forms read H
#   in place by masked gathers (gather), without XLA's padded copy (16.8 MB written and read
#   per call at n = 18). Prediction: 1x1 40-50 us, 2x1 within 5 us of 1x1; the s forms
#   within +-20 % of their plain ones; the g forms 5-12 us faster than theirs. The best
#   becomes the default.
# (2) viploco-bench env, mixed terrain, 4,096 envs, default (the kernel, the default since
#   session 42) then --physics.no-unrolled-cholesky (MJX's solves) (one process each, same
#   machine). Session 42, across two machines: 545.3k with the kernel (at 4x4) / 494.0k
#   with MJX's (+10.4 %). Prediction at 2x2: +10 to +14 %.
# (3) iteration_bench.py --variants default,mjx_cholesky (one process). Session 42,
#   across two machines: 0.3865 s with the kernel (at 4x4) / 0.4142 s with MJX's.
#   Prediction at 2x2: the kernel 27 to 33 ms faster.
# Run as: CALL_S=540 timeout 550 bash experiments/bench/gpu_call_s43a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-540}
START=$SECONDS
left() { echo $((CALL_S - (SECONDS - START) - 10)); }
run 90 python3 experiments/bench/spd_solve_bench.py --tiles 1x1,2x1,4x4,1x1s,2x2s,1x1g,2x2g --out $OUT/bench/spd_solve
ENV="$B env --robot go1 --envs 4096 --steps 40 --repeats 3 --terrain mixed --no-bare"
[ $(left) -ge 60 ] && run 60 $ENV --out $OUT/bench/env_go1_mixed_default.json
[ $(left) -ge 60 ] && run 60 $ENV --physics.no-unrolled-cholesky \
  --out $OUT/bench/env_go1_mixed_mjx_cholesky.json
L=$(left); [ $L -ge 240 ] && run $L python3 experiments/bench/iteration_bench.py \
  --flags "$S32A_FLAGS" --variants default,mjx_cholesky --iterations ${ITERS:-8} --trace 1 \
  --out $OUT/bench/iteration_s43a
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
