#!/usr/bin/env bash
# Session-4 call B (prepared 2026-12-16): where the Go1 mixed-terrain env step spends its
# time on the GPU, one part at a time replaced by a constant (experiments/bench/env_ablation.py),
# 4096 envs, one process; the first row is repeated at the end (drift). About 5 minutes.
# Needs .whl/ (carried). Fetch $OUT/env_ablation.json -> experiments/results/gpu_<card>_<date>_s4/.
set -u
source experiments/bench/gpu_setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
run 420 python3 experiments/bench/env_ablation.py --envs 4096 --steps 50 --repeats 3 \
  --out $OUT/env_ablation.json
echo "=== $(date +%T) done"
