#!/usr/bin/env bash
# GPU call B of session 42: the SPD solve kernel, now tiled. Call A (gpu_call_s42a.sh) found
# the first kernel (a thread per env, the factor as n^3 / 6 scalar steps in registers)
# correct but 224 s to compile at n = 18, so neither the env nor the iteration with
# --physics.unrolled-cholesky finished inside its limit. The tiled kernel
# (viploco.env.spd_solve._tiled_kernel: 4 systems padded to 32 x 32 per program, ~5 n tile
# operations; its Triton IR is 33 kB against 311 kB) should compile in seconds.
# (1) spd_solve_bench.py with two more tilings. Prediction: compile < 20 s each;
#   spd_solve 10-30 us per call (cholesky, cuSOLVER + cuBLAS: 112 us in call A).
# (2) env default vs --physics.unrolled-cholesky (one process each). Prediction: +8 to +16 %.
# (3) iteration_bench unrolled_cholesky (default: call A's 0.414 s on an H100). Prediction: -15 to -30 ms per iteration
#   (0.414 s in call A), 256-267k env steps/s.
# Run as: CALL_S=300 timeout 310 bash experiments/bench/gpu_call_s42b.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-300}
START=$SECONDS
left() { echo $((CALL_S - (SECONDS - START) - 10)); }
run 80 python3 experiments/bench/spd_solve_bench.py --tiles 2x2,8x8 --out $OUT/bench/spd_solve
ENV="$B env --robot go1 --envs 4096 --steps 40 --repeats 3 --terrain mixed --no-bare"
# On an H100 the default env and iteration rows are call A's (same card type, this session;
# the budget left after two refused starts has no room for them). Elsewhere the env default
# runs here, for a same-call ratio.
H100=0; nvidia-smi --query-gpu=name --format=csv,noheader | grep -q H100 && H100=1
[ $H100 = 0 ] && [ $(left) -ge 60 ] && run 60 $ENV --out $OUT/bench/env_go1_mixed_default.json
[ $(left) -ge 70 ] && run 70 $ENV --physics.unrolled-cholesky \
  --out $OUT/bench/env_go1_mixed_unrolled_cholesky.json
L=$(left); [ $L -ge 130 ] && run $L python3 experiments/bench/iteration_bench.py \
  --flags "$S32A_FLAGS" --variants unrolled_cholesky --iterations ${ITERS:-8} --trace 1 \
  --out $OUT/bench/iteration_s42b
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
