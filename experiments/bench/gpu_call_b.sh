#!/usr/bin/env bash
# The one GPU call of the session (issues 2-5): env/depth/planner benchmarks, then Go1
# training for the remaining time (killed by `timeout`; the last checkpoint + policy bundle
# are kept). Everything lands in $OUT (max 8 files).
set -u
source experiments/bench/gpu_setup.sh || exit 1
run 90 $B env --robot go1 --envs 4096 --terrain flat --steps 40 --repeats 2 --out $OUT/env_go1_flat.json
run 45 $B depth --envs 4096 --cull-boxes 0,8 --repeats 10 --out $OUT/depth.json
run 90 $B env --robot go1 --envs 4096 --terrain mixed --steps 40 --repeats 2 --out $OUT/env_go1_mixed.json
run 60 $B planner --robot go1 --robots 1 --repeats 5 --out $OUT/planner.json
run 40 $B env --robot cassie --envs 4096 --terrain flat --steps 20 --repeats 2 --no-bare --out $OUT/env_cassie_flat.json
run 40 $B env --robot trona1w --envs 4096 --terrain flat --steps 20 --repeats 2 --no-bare --out $OUT/env_trona1w_flat.json
left=$(( 450 - SECONDS )); echo "=== $(date +%T) training for ${left}s"
timeout $left python3 -m viploco.cli.train --robot go1 --preset quick --iterations 100000 \
  --train.checkpoint-every 20 --no-tensorboard --out /tmp/run_go1 2>&1 | grep -v -i "import warp\|mujoco_warp" | tail -5
cp /tmp/run_go1/metrics.jsonl $OUT/train_go1_metrics.jsonl 2>/dev/null
tar czf $OUT/go1_policy.tgz -C /tmp/run_go1 policy config.json 2>/dev/null
nvidia-smi --query-gpu=name,memory.used --format=csv,noheader
echo "=== $(date +%T) done"
