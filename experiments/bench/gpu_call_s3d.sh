#!/usr/bin/env bash
# Session-3 call D (about 9 min, the session's last device time): Go1 training speed with
# 2 internal-model updates of 80 sequences (vs 10 x 16), the unrolled planner's 1-robot
# latency, and (if the lease leaves time) the paper-protocol evaluation (no planner) of the built-in Go1 policy.
set -u
source experiments/bench/gpu_setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
mkdir -p $OUT/bench
FEET="--env.physics.no-collide-penalty-bodies --env.physics.no-collide-termination-bodies"
run 170 $B planner --robot go1 --repeats 5 --robots 1 --out $OUT/bench/planner_1_unrolled.json
echo "=== $(date +%T) training (2 x 80 model updates)"
timeout 160 python3 -m viploco.cli.train --robot go1 --preset quick --iterations 100000 $FEET \
  --train.model-updates 2 --train.model-batch 80 --train.checkpoint-every 1000 --no-tensorboard \
  --time-limit-s 148 --out /tmp/run_2x80 2>&1 | grep -v -i "import warp\|mujoco_warp" \
  | tr '\r' '\n' | awk '/limit|rror|run folder/' | tail -5
cp /tmp/run_2x80/metrics.jsonl $OUT/train_go1_2x80_metrics.jsonl; cp /tmp/run_2x80/config.json $OUT/train_go1_2x80_config.json
run 165 python3 -m viploco.cli.eval --robot go1 --preset paper --planner none --out $OUT/ev_none
ls -la $OUT
echo "=== $(date +%T) done"
