#!/usr/bin/env bash
# GPU call A prepared in session 41 (for the next session): the unrolled SPD solve
# (viploco.env.spd_solve, --env.physics.unrolled-cholesky, off by default: every Cholesky
# solve of the physics step, the mass matrix's and Newton's), now a Triton kernel. Session 41's only try (gpu_call_s41b.sh, Pallas's default Mosaic GPU
# backend then) finished neither step in ~50 s each.
# (1) experiments/bench/spd_solve_bench.py: 4,096 systems of n = 18 (Go1), 100 chained
#   solves per program; rows printed as measured. Session 41's H100 profile: cuSOLVER potrf
#   + cuBLAS trsm ~31 ms per training iteration for 400 factorisations and 500 solve pairs.
#   Prediction: cholesky 50-90 us per call; spd_solve 5-20 us (one kernel, a thread per
#   env, ~2,300 FMAs each, the batch read once), compiled in < 30 s; rel_error <= 1e-5.
# (2) viploco-bench env, mixed terrain, 4,096 envs, default then with
#   --physics.unrolled-cholesky (one process each). All 4 factorisations and 5 solve pairs
#   per physics step go (~31 ms per 25-step rollout, ~1.2 ms of ~8.3 per control step;
#   their pointer-array copies, memcpy32_post, 8 ms per iteration, likely too), replaced
#   by 5 kernel calls of ~5-20 us. Prediction: +8 to +16 %.
# (3) iteration_bench.py --variants default,unrolled_cholesky (one process, s32a's five
#   options). Prediction: -18 to -30 ms per iteration, i.e. 0.414 -> 0.384-0.396 s,
#   259-267k env steps/s on an H100; busy time down by as much.
# If (3) gains >= 5 ms: the 10-minute training with the option (NOTES, session 41, "Next
# GPU session").
# Run as: CALL_S=480 timeout 490 bash experiments/bench/gpu_call_s42a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-480}
START=$SECONDS
left() { echo $((CALL_S - (SECONDS - START) - 10)); }
run 120 python3 experiments/bench/spd_solve_bench.py --out $OUT/bench/spd_solve
ENV="$B env --robot go1 --envs 4096 --steps 40 --repeats 3 --terrain mixed --no-bare"
[ $(left) -ge 60 ] && run 60 $ENV --out $OUT/bench/env_go1_mixed_default.json
[ $(left) -ge 90 ] && run 90 $ENV --physics.unrolled-cholesky \
  --out $OUT/bench/env_go1_mixed_unrolled_cholesky.json
L=$(left); [ $L -ge 150 ] && run $L python3 experiments/bench/iteration_bench.py \
  --flags "$S32A_FLAGS" --variants default,unrolled_cholesky --iterations ${ITERS:-8} --trace 1 \
  --out $OUT/bench/iteration_s42a
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
