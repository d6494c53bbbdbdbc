#!/usr/bin/env bash
# Session-3 call C: flat env benchmarks for the bipeds (full env vs bare physics), Go1 at
# 1024/16384 envs, then brief default-config training of Cassie and TronA1-W.
# Env: BENCH_FLAGS / TRAIN_FLAGS (physics switches), BIPED_TRAIN_S (seconds per biped run, compile included).
set -u
source experiments/bench/gpu_setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
mkdir -p $OUT/bench
run 60 $B env --robot cassie --envs 4096 --terrain flat --steps 20 --repeats 2 ${BENCH_FLAGS:-} --out $OUT/bench/env_cassie_flat.json
run 60 $B env --robot trona1w --envs 4096 --terrain flat --steps 20 --repeats 2 ${BENCH_FLAGS:-} --out $OUT/bench/env_trona1w_flat.json
for R in cassie trona1w; do
  echo "=== $(date +%T) training $R for ${BIPED_TRAIN_S:-150}s"
  python3 -m viploco.cli.train --robot $R --preset quick --iterations 100000 ${TRAIN_FLAGS:-} \
    --train.checkpoint-every 1000 --no-tensorboard --time-limit-s ${BIPED_TRAIN_S:-150} --out /tmp/run_$R 2>&1 \
    | grep -v -i "import warp\|mujoco_warp" | tr '\r' '\n' | awk 'NR%20==0 || /limit|rror|run folder/' | tail -8
  cp /tmp/run_$R/metrics.jsonl $OUT/train_${R}_metrics.jsonl; cp /tmp/run_$R/config.json $OUT/train_${R}_config.json
done
echo "=== $(date +%T) done"
