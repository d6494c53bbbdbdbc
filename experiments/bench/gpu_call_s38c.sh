#!/usr/bin/env bash
# GPU call C of session 38: what `--deterministic` (XLA's --xla_gpu_deterministic_ops=true)
# costs in training and in the planner. Call A of this session found that it makes an
# evaluation repeat itself bit for bit (30 of 30 cells, two processes) for +19 % wall time
# on a warm cache (32 s against 27 s). Training and the planner were not measured.
# One process per setting (XLA flags are per process), the default first, same machine:
# the iteration (default config, 4,096 envs) and one planner control step (paper settings,
# one robot).
# Prediction (NOTES, session 38): the iteration +5 to +30 % (MJX's scatter-adds into bodies
# and dofs become sorted scatters; the model update and PPO have few scatters), the planner
# within +-10 %.
# Run as: timeout 560 bash experiments/bench/gpu_call_s38c.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
DET="--xla_gpu_deterministic_ops=true"
for tag in default det; do
  X=""; [ $tag = det ] && X=$DET
  XLA_FLAGS="$X" run 180 python3 experiments/bench/iteration_bench.py --flags "$S32A_FLAGS" \
    --variants default --iterations 8 --out $OUT/bench/iteration_$tag
done
for tag in default det; do
  X=""; [ $tag = det ] && X=$DET
  XLA_FLAGS="$X" run 90 $B planner --robot go1 --robots 1 --repeats 10 --out $OUT/bench/planner_$tag.json
done
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
