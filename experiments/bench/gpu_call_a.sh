#!/usr/bin/env bash
# GPU call A (issues 2, 3, 5): env (flat, 3 robots; mixed Go1), depth, planner latency.
set -u
source experiments/bench/gpu_setup.sh || exit 1
B="python3 -m viploco.cli.bench"
run() { echo "=== $(date +%T) $*"; timeout "$1" "${@:2}" 2>&1 | grep -v -i "import warp\|mujoco_warp"; }
run 130 $B env --robot go1 --envs 4096 --terrain flat --out $OUT/env_go1_flat.json
run 60 $B depth --envs 4096 --cull-boxes 0,8 --out $OUT/depth.json
run 130 $B env --robot go1 --envs 4096 --terrain mixed --out $OUT/env_go1_mixed.json
run 90 $B planner --robot go1 --robots 1,1024 --out $OUT/planner.json
run 70 $B env --robot cassie --envs 4096 --terrain flat --no-bare --out $OUT/env_cassie_flat.json
run 70 $B env --robot trona1w --envs 4096 --terrain flat --no-bare --out $OUT/env_trona1w_flat.json
echo "=== $(date +%T) done"
