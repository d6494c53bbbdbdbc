#!/usr/bin/env bash
# Session-4 call C (prepared 2026-12-16): Go1 training speed end to end in one call: the
# default (10 internal-model updates of 16 sequences) against 2 updates of 80 sequences
# (the same sequences per iteration, 5x fewer sequential GRU steps), both with the current
# defaults (feet-only contacts, per-foot slots). steps/s per iteration are in each
# metrics.jsonl (compilation excluded after the first iteration). About 5 minutes.
# Needs .whl/ (carried). Fetch $OUT/run_*/{metrics.jsonl,config.json}.
set -u
source experiments/bench/gpu_setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
train() {  # train NAME FLAGS...
  echo "=== $(date +%T) training $1: ${*:2}"
  timeout 150 python3 -m viploco.cli.train --robot go1 --preset quick --iterations 100000 \
    --train.checkpoint-every 1000 --no-tensorboard --time-limit-s 125 --out $OUT/run_$1 "${@:2}" \
    2>&1 | grep -v -i "import warp\|mujoco_warp" | tr '\r' '\n' | awk '/limit|rror|run folder/' | tail -5
  rm -rf $OUT/run_$1/checkpoints $OUT/run_$1/policy
}
train 10x16
train 2x80 --train.model-updates 2 --train.model-batch 80
ls -la $OUT $OUT/run_*
echo "=== $(date +%T) done"
