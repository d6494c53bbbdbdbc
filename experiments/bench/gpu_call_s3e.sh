#!/usr/bin/env bash
# Session-3 call E (the last ~5 min of device time): the unrolled planner's 1-robot latency
# with the scanned baseline in the same call (any card), then Go1 training speed with
# 2 internal-model updates of 80 sequences (feet-only contacts).
set -u
source experiments/bench/gpu_setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
mkdir -p $OUT/bench
P="$B planner --robot go1 --repeats 5 --robots 1"
run 50 $P --mppi.no-unroll-horizon --mppi.no-unroll-iterations --out $OUT/bench/planner_1_scanned.json
run 150 $P --out $OUT/bench/planner_1_unrolled.json
FEET="--env.physics.no-collide-penalty-bodies --env.physics.no-collide-termination-bodies"
echo "=== $(date +%T) training (2 x 80 model updates)"
timeout 150 python3 -m viploco.cli.train --robot go1 --preset quick --iterations 100000 $FEET \
  --train.model-updates 2 --train.model-batch 80 --train.checkpoint-every 1000 --no-tensorboard \
  --time-limit-s 135 --out $OUT/run_2x80 2>&1 | grep -v -i "import warp\|mujoco_warp" \
  | tr '\r' '\n' | awk '/limit|rror|run folder/' | tail -5
rm -rf $OUT/run_2x80/checkpoints $OUT/run_2x80/policy; ls -la $OUT $OUT/run_2x80
echo "=== $(date +%T) done"
