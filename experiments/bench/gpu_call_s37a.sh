#!/usr/bin/env bash
# GPU call A of session 37 (prepared 2026-12-24 in session 36): the training iteration with
# CUDA graphs for whole while loops and conditionals ($CMDBUF in gpu_setup.sh:
# --xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL --xla_gpu_graph_min_graph_size=1)
# against XLA's default command buffers, the default config (s32a's five options), one
# process each (XLA flags are per process) on the same warm machine, the default first.
# Why: session 36's iteration took 0.452 s with the card busy 407 ms; ~45 ms per iteration
# were idle. The one update alone has ~4 ms idle of ~20 (session 35/36 model_update_bench),
# i.e. ~40 ms over the 10 updates, at ~3 us per kernel launch: a launch-bound stretch that
# graphs can take off the host. MJX's solver loop (a dynamic while_loop, 3 predicate checks
# per physics step, 300 per iteration) returns to the host for each check without graphs.
# Sessions 29-30 found graphs did nothing for the planner and for the update of that time
# (48 ms, then dominated by cuDNN kernels); the training iteration was never tried.
# The first process also times `mjx_step` (--env.physics.no-reuse-mass-factor: plain mjx.step,
# with implicitfast's second factorisation of M, the form before session 36) against the
# default (that factorisation skipped, the same physics: tests/env/test_integrator.py).
# Run as: CALL_S=580 timeout 590 bash experiments/bench/gpu_call_s37a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-580}
START=$SECONDS
# the default's first iteration took 125 s on a cold cache in session 36; 13 warm + 8 timed
# follow; the second variant compiles again (~80-125 s)
run 330 python3 experiments/bench/iteration_bench.py --flags "$S32A_FLAGS" --variants default,mjx_step \
  --iterations 8 --trace 0 --out $OUT/bench/iteration_default
LEFT=$((CALL_S - (SECONDS - START) - 10))
XLA_FLAGS="$CMDBUF" run $LEFT python3 experiments/bench/iteration_bench.py --flags "$S32A_FLAGS" \
  --variants default --iterations 8 --trace 0 --out $OUT/bench/iteration_cmdbuf
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
