#!/usr/bin/env bash
# Ran in session 41 (call 5, H100, 06:05-06:07 UTC, CALL_S=105): neither step finished in its
# time (no row; experiments/results/gpu_2026-12-25_s41/README.md). The kernel then lowered to
# Pallas's default Mosaic GPU backend; it asks for Triton since. Prepared again as s42a.
# GPU call B of session 41, on the ~250 s of device time left after calls 1-4: does the
# unrolled SPD solve (viploco.env.spd_solve, PhysicsConfig.solver_unrolled_hessian, off by
# default) compile as a Pallas kernel on the card, how fast is it, and what does it do to
# the env?
# (1) experiments/bench/spd_solve_bench.py, 4,096 systems of n = 18 (Go1), 100 chained
#   solves per program. Call 1's profile: cuSOLVER potrf + cuBLAS trsm ~31 ms per training
#   iteration for 400 factorisations and 500 solve pairs, i.e. cholesky ~60-80 us per call.
#   Prediction: cholesky 50-90 us; spd_solve 5-20 us (one kernel, a thread per env,
#   ~2,300 FMAs each, the batch read once); rel_error <= 1e-5. If the Pallas (Triton)
#   lowering rejects the kernel, its row says so.
# (2) viploco-bench env, mixed terrain, 4,096 envs, with --physics.solver-unrolled-hessian,
#   then the default (one process each). The solver's 3 factorisations and solves per
#   physics step are 3/4 of the factorisations and 3/5 of the solves above (~22 ms per
#   iteration of 25 control steps, ~0.9 ms per control step of ~8.3). Prediction: +6 to
#   +11 % control steps/s.
# Run as: CALL_S=150 timeout 160 bash experiments/bench/gpu_call_s41b.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-150}
START=$SECONDS
left() { echo $((CALL_S - (SECONDS - START) - 5)); }
run 50 python3 experiments/bench/spd_solve_bench.py --out $OUT/bench/spd_solve
ENV="$B env --robot go1 --envs 4096 --steps 40 --repeats 3 --terrain mixed --no-bare"
[ $(left) -ge 35 ] && run $(left) $ENV --physics.solver-unrolled-hessian \
  --out $OUT/bench/env_go1_mixed_unrolled_hessian.json
[ $(left) -ge 30 ] && run $(left) $ENV --out $OUT/bench/env_go1_mixed_default.json
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
