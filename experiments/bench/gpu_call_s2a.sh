#!/usr/bin/env bash
# Session-2 call A (about 9.5 min): env/depth/planner benchmarks, then Go1 training with the
# default config, stopped cleanly by --time-limit-s (checkpoint + policy bundle written).
# Files land in $OUT: bench/*.json, go1_run.tgz (policy bundle, config, metrics), log.
set -u
source experiments/bench/gpu_setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
mkdir -p $OUT/bench
run 75 $B env --robot go1 --envs 4096 --terrain flat --steps 40 --repeats 2 --out $OUT/bench/env_go1_flat.json
run 40 $B depth --envs 4096 --cull-boxes 0,8 --repeats 10 --out $OUT/bench/depth.json
run 75 $B env --robot go1 --envs 4096 --terrain mixed --steps 40 --repeats 2 --out $OUT/bench/env_go1_mixed.json
run 60 $B planner --robot go1 --robots 1,1024 --repeats 5 --out $OUT/bench/planner.json
left=$(( ${BUDGET_S:-560} - SECONDS )); echo "=== $(date +%T) training for ${left}s"
python3 -m viploco.cli.train --robot go1 --preset quick --iterations 100000 \
  --train.checkpoint-every 25 --no-tensorboard --time-limit-s $left --out /tmp/run_go1 2>&1 \
  | grep -v -i "import warp\|mujoco_warp" | tr '\r' '\n' | awk 'NR%20==0 || /resumed|limit|error|Error|run folder/' | tail -40
tar czf $OUT/go1_run.tgz -C /tmp/run_go1 policy config.json metrics.jsonl 2>/dev/null
ls -la $OUT/go1_run.tgz; nvidia-smi --query-gpu=name,memory.used --format=csv,noheader
echo "=== $(date +%T) done"
