#!/usr/bin/env bash
# GPU call A prepared in session 40 (for the next session): (1) PPO's update with bf16 matrix
# products (--ppo.matmul-precision bf16, an option since session 40) against the default,
# (2) the env with CUDA graphs for whole loops ($CMDBUF) now that every loop of the env step
# has a known trip count, (3) which part of the internal model's update is not repeatable
# under --deterministic.
# (1) iteration_bench.py --variants default,ppo_bf16 (one process; s32a's five options).
#   Session 39's profile: PPO busy 36.8 ms per iteration, its GEMMs ~11 ms of it (TF32).
#   Prediction (NOTES, session 40): ppo_bf16 -3 to -6 ms per iteration (only the GEMMs'
#   tensor-core time halves; the loss's elementwise work and the optimizer stay). The rows'
#   s_per_iteration_back_to_back (new: no host wait between iterations, as the run-ahead
#   trainer runs them) 2-8 ms below s_per_iteration.
# (2) viploco-bench env, mixed terrain, 4096 envs: the default, then (other processes)
#   XLA_FLAGS="$CMDBUF --xla_gpu_command_buffer_unroll_loops=true" and "$CMDBUF" alone. In
#   session 37 $CMDBUF made the iteration 8 ms slower, while the solver's loop still had a
#   data-dependent exit (a conditional graph node per trip). With unroll_loops (default off)
#   XLA unrolls a command-buffer loop whose trip count it knows into the graph, which since
#   session 40 is every loop of the env step (the solver's and the line searches' trips, the
#   substeps). Prediction: +0 to +15 % control steps/s with the unrolled graphs, less with
#   $CMDBUF alone; if neither gains, the loops' graph launches are not what keeps the card
#   idle in the rollout. (If XLA does not know the flag, that process aborts and says so.)
# (3) experiments/bench/update_repeat.py: one update's loss and gradient, 3 repeats in one
#   process from one compiled program, compared leaf by leaf with the first; with and
#   without --deterministic (one process each). Session 40's two training runs under
#   --deterministic differed from the first model update on (1e-7 to 4e-4 relative).
#   Prediction: without the flag, most gradient leaves differ; with it, the loss metrics
#   (the forward) are identical and a few leaves differ, of one kind of layer (a
#   scatter-add's or a convolution's gradient).
# Run as: CALL_S=570 timeout 580 bash experiments/bench/gpu_call_s41a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-570}
START=$SECONDS
left() { echo $((CALL_S - (SECONDS - START) - 10)); }
run ${IT_S:-330} python3 experiments/bench/iteration_bench.py --flags "$S32A_FLAGS" \
  --variants default,ppo_bf16 --iterations ${ITERS:-8} --trace 1 --out $OUT/bench/iteration_s41a
ENV="$B env --robot go1 --envs 4096 --steps 40 --repeats 3 --terrain mixed --no-bare"
[ $(left) -ge 60 ] && run 60 $ENV --out $OUT/bench/env_go1_mixed_default.json
[ $(left) -ge 60 ] && XLA_FLAGS="$CMDBUF --xla_gpu_command_buffer_unroll_loops=true" run 60 \
  $ENV --out $OUT/bench/env_go1_mixed_cmdbuf_unroll.json
[ $(left) -ge 60 ] && XLA_FLAGS="$CMDBUF" run 60 $ENV --out $OUT/bench/env_go1_mixed_cmdbuf.json
L=$(left); [ $L -ge 90 ] && run $((L < 110 ? L : 110)) python3 experiments/bench/update_repeat.py \
  --deterministic --out $OUT/bench/repeat_det
L=$(left); [ $L -ge 60 ] && run $L python3 experiments/bench/update_repeat.py --out $OUT/bench/repeat_default
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
