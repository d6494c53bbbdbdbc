#!/usr/bin/env bash
# Last-resort GPU call (little device time left): env flat + mixed (Go1), depth, planner.
set -u
source experiments/bench/gpu_setup.sh || exit 1
B="python3 -m viploco.cli.bench"
run() { echo "=== $(date +%T) $*"; timeout "$1" "${@:2}" 2>&1 | grep -v -i "import warp\|mujoco_warp"; }
run 85 $B env --robot go1 --envs 4096 --terrain flat --steps 40 --repeats 2 --out $OUT/env_go1_flat.json
run 40 $B depth --envs 4096 --cull-boxes 0,8 --repeats 10 --out $OUT/depth.json
run 85 $B env --robot go1 --envs 4096 --terrain mixed --steps 40 --repeats 2 --out $OUT/env_go1_mixed.json
run 55 $B planner --robot go1 --robots 1 --repeats 5 --out $OUT/planner.json
echo "=== $(date +%T) done"
