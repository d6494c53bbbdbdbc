#!/usr/bin/env bash
# GPU call 1 (issues 2 and 3): flat env for three robots, mixed-terrain env, depth renderer.
set -u
source experiments/bench/gpu_setup.sh || exit 1
B="python3 -m viploco.cli.bench"
run() { echo "=== $(date +%T) $*"; timeout "$1" "${@:2}" 2>&1 | grep -v -i "import warp\|mujoco_warp"; }
run 150 $B env --robot go1 --envs 4096 --terrain flat --out $OUT/env_go1_flat_4096.json
run 100 $B depth --envs 1024,4096 --cull-boxes 0,8 --out $OUT/depth.json
run 150 $B env --robot go1 --envs 4096 --terrain mixed --out $OUT/env_go1_mixed.json
run 100 $B env --robot cassie --envs 4096 --terrain flat --out $OUT/env_cassie_flat.json
run 100 $B env --robot trona1w --envs 4096 --terrain flat --out $OUT/env_trona1w_flat.json
echo "=== $(date +%T) done"
