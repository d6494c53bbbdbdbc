#!/usr/bin/env bash
# Next GPU session, call D (prepared 2026-12-16; the first to drop if time is short): Go1
# training speed end to end, the default (10 internal-model updates of 16 sequences x 64
# steps) against 10 updates of 32 sequences x 32 steps (the same model steps per iteration,
# half the sequential GRU steps per update; session 11's CPU A/B found it learns the model
# nearly as well, while 2 updates of 80, the earlier candidate, learned it several times
# slower: experiments/results/cpu_model_update_ab/); steps/s per iteration are in each
# metrics.jsonl (the first iteration holds the compilation). Then the planner with bf16 and
# scoring after the rollout, and the plans' agreement across precisions
# (planner_precision_check.py).
# Run as: timeout 580 bash experiments/bench/gpu_call_s6d.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
set -u
source experiments/bench/gpu_setup.sh || exit 1
train() {  # train NAME FLAGS...
  echo "=== $(date +%T) training $1: ${*:2}"
  timeout 160 python3 -m viploco.cli.train --robot go1 --preset quick --iterations 100000 \
    --train.checkpoint-every 1000 --no-tensorboard --time-limit-s 130 --out /tmp/run_$1 "${@:2}" \
    2>&1 | grep -v -i "import warp\|mujoco_warp" | tr '\r' '\n' | awk '/limit|rror|run folder/' | tail -5
  tar rf $OUT/results.tar -C /tmp run_$1/metrics.jsonl run_$1/config.json
}
train 10x16
train 10x32x32 --train.model-batch 32 --train.model-seq-len 32
run 90 $B planner --robot go1 --robots 1 --repeats 5 --mppi.score-after-rollout \
  --mppi.matmul-precision bf16 --out $OUT/bench/planner_1_after_bf16.json
run 90 python3 experiments/bench/planner_precision_check.py --robots 8 \
  --out $OUT/bench/planner_precision.json
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
