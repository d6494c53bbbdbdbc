#!/usr/bin/env bash
# Minimal GPU call (about 3 minutes of device time left): Go1 flat env + bare physics, depth,
# Go1 mixed-terrain env.
set -u
source experiments/bench/gpu_setup.sh || exit 1
run 70 $B env --robot go1 --envs 4096 --terrain flat --steps 40 --repeats 2 --out $OUT/env_go1_flat.json
run 30 $B depth --envs 4096 --cull-boxes 0 --repeats 10 --out $OUT/depth.json
run 55 $B env --robot go1 --envs 4096 --terrain mixed --steps 40 --repeats 2 --no-bare --out $OUT/env_go1_mixed.json
echo "=== $(date +%T) done"
