#!/usr/bin/env bash
# Session-3 call A (about 9.5 min): physics-contact variants of the Go1 env (mixed + flat),
# planner latency (unrolled vs scanned) and 1024-robot throughput, then Go1 training with
# feet-only solver contacts ($TRAIN_FLAGS), stopped by --time-limit-s.
# Files in $OUT: bench/*.json, go1_run.tgz (policy bundle, config, metrics).
set -u
source experiments/bench/gpu_setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
mkdir -p $OUT/bench
NOPEN="--physics.no-collide-penalty-bodies"
FEET="--physics.no-collide-penalty-bodies --physics.no-collide-termination-bodies"
M="$B env --robot go1 --envs 4096 --steps 40 --repeats 2"
run 80 $M --terrain mixed --out $OUT/bench/env_go1_mixed_full.json
run 60 $M --terrain mixed --no-bare $NOPEN --out $OUT/bench/env_go1_mixed_nopen.json
run 60 $M --terrain mixed $FEET --out $OUT/bench/env_go1_mixed_feet.json
run 60 $M --terrain flat $FEET --out $OUT/bench/env_go1_flat_feet.json
P="$B planner --robot go1 --repeats 5"
run 90 $P --robots 1 --out $OUT/bench/planner_1_unrolled.json
run 90 $P --robots 1 --mppi.no-unroll-horizon --mppi.no-unroll-iterations --out $OUT/bench/planner_1_scanned.json
run 150 $P --robots 1024 --repeats 3 --out $OUT/bench/planner_1024_unrolled.json
left=$(( ${BUDGET_S:-560} - SECONDS )); echo "=== $(date +%T) training for ${left}s"
python3 -m viploco.cli.train --robot go1 --preset quick --iterations 100000 ${TRAIN_FLAGS:-} \
  --train.checkpoint-every 25 --no-tensorboard --time-limit-s $left --out /tmp/run_go1 2>&1 \
  | grep -v -i "import warp\|mujoco_warp" | tr '\r' '\n' | awk 'NR%20==0 || /resumed|limit|rror|run folder/' | tail -40
tar czf $OUT/go1_run.tgz -C /tmp/run_go1 policy config.json metrics.jsonl 2>/dev/null
ls -la $OUT/go1_run.tgz; nvidia-smi --query-gpu=name,memory.used --format=csv,noheader
echo "=== $(date +%T) done"
