#!/usr/bin/env bash
# Session-4 call A (prepared 2026-12-16; no device time was left that session): the A/Bs of
# the levers written on CPU, each against its baseline in the same call (any card):
#   1. Go1 mixed terrain, 4096 envs: per-foot slots (default 3 per foot; and 2) vs the shared
#      6-box window (--tiles.slots-per-foot 0); Go1 flat feet-only for the ratio;
#   2. planner, 1 robot, paper settings: backend default (TF32) vs bf16 vs f32 matmuls, and
#      scoring after the rollout (alone, with bf16); 1024 robots bf16; the plans' agreement
#      (planner_precision_check.py);
# Needs .whl/ (carried; see gpu_setup.sh for the list). About 8 minutes on an H100.
# Fetch: $OUT/bench/*.json -> experiments/results/gpu_<card>_<date>_s4/.
set -u
source experiments/bench/gpu_setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
mkdir -p $OUT/bench
EB="$B env --robot go1 --envs 4096 --steps 50 --repeats 3"
run 90 $EB --terrain mixed --out $OUT/bench/env_go1_mixed_perfoot.json
run 90 $EB --terrain mixed --no-bare --tiles.slots-per-foot 2 --out $OUT/bench/env_go1_mixed_perfoot2.json
run 90 $EB --terrain mixed --no-bare --tiles.slots-per-foot 0 --out $OUT/bench/env_go1_mixed_window.json
run 60 $EB --terrain flat --out $OUT/bench/env_go1_flat.json
P="$B planner --robot go1 --repeats 5"
run 60 $P --robots 1 --out $OUT/bench/planner_1_default.json
run 60 $P --robots 1 --mppi.matmul-precision bf16 --out $OUT/bench/planner_1_bf16.json
run 60 $P --robots 1 --mppi.matmul-precision f32 --out $OUT/bench/planner_1_f32.json
run 60 $P --robots 1 --mppi.score-after-rollout --out $OUT/bench/planner_1_after.json
run 60 $P --robots 1 --mppi.score-after-rollout --mppi.matmul-precision bf16 --out $OUT/bench/planner_1_after_bf16.json
run 60 $P --robots 1024 --repeats 2 --mppi.matmul-precision bf16 --out $OUT/bench/planner_1024_bf16.json
run 60 python3 experiments/bench/planner_precision_check.py --robots 8 --out $OUT/bench/planner_precision.json
ls -la $OUT $OUT/bench
echo "=== $(date +%T) done"
