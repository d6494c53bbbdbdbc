#!/usr/bin/env bash
# GPU call A prepared in session 43 (NOTES "Next GPU session (from session 43)"): the SPD
# kernel's new default form (1 system x 1 warp per program, H read in place: `GATHER`) inside
# the env and the training iteration, against MJX's solves, on one machine.
# (1) spd_solve_bench.py, 4,096 systems of n = 18: the default (now 1x1g) beside 1x1sg,
#   2x1g, 1x2g and 2x2 (session 42's default). Session 43 (H100): 1x1g 22.8 us, 2x2g 38.3,
#   2x2 53.1, 1x1s 46.7, MJX's 114.9. Prediction: 1x1sg within +-15 % of 1x1g; 2x1g and 1x2g
#   within 10 us of 1x1g.
# (2) viploco-bench env, mixed terrain, 4,096 envs, default then --physics.no-unrolled-cholesky
#   (one process each). Session 43 at 2x2: 551.5k against 491.8k. Prediction with 1x1g: 575k
#   to 600k (+17 to +22 % over MJX's solves).
# (3) iteration_bench.py --variants default,mjx_cholesky (one process). Session 43 at 2x2:
#   0.383 against 0.419 s. Prediction with 1x1g: 0.360-0.370 s (-15 to -20 ms against 2x2),
#   ~280k env steps/s.
# Run as: CALL_S=540 timeout 550 bash experiments/bench/gpu_call_s44a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-540}
START=$SECONDS
left() { echo $((CALL_S - (SECONDS - START) - 10)); }
run 90 python3 experiments/bench/spd_solve_bench.py --tiles 1x1sg,2x1g,1x2g,2x2 --out $OUT/bench/spd_solve
ENV="$B env --robot go1 --envs 4096 --steps 40 --repeats 3 --terrain mixed --no-bare"
[ $(left) -ge 60 ] && run 60 $ENV --out $OUT/bench/env_go1_mixed_default.json
[ $(left) -ge 60 ] && run 60 $ENV --physics.no-unrolled-cholesky \
  --out $OUT/bench/env_go1_mixed_mjx_cholesky.json
L=$(left); [ $L -ge 240 ] && run $L python3 experiments/bench/iteration_bench.py \
  --variants default,mjx_cholesky --iterations ${ITERS:-8} --trace 1 \
  --out $OUT/bench/iteration_s44a
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
