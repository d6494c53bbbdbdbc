#!/usr/bin/env bash
# GPU call C of session 43 (run inline on the warm H100 after call B, 2026-12-25 10:24 UTC;
# recorded here as it ran): issue 4's brief trainings of the two other morphologies with the
# default config of that session (the five x options and the SPD kernel on), 150 s each
# (compile included), the quick preset (4,096 envs, full-size networks).
# Run as: timeout 400 bash experiments/bench/gpu_call_s43b.sh (carry .whl). Comes back under
# $OUT/run_cassie/ and $OUT/run_trona1w/: metrics.jsonl and config.json.
source experiments/bench/gpu_setup.sh >/dev/null 2>&1 || exit 1
for r in cassie trona1w; do
  mkdir -p $OUT/run_$r; echo "=== $(date +%T) $r"
  timeout 185 python3 -m viploco.cli.train --robot $r --preset quick --iterations 100000 \
    --no-tensorboard --time-limit-s 150 --out /tmp/run_$r 2>&1 | grep -v -i "warp" \
    | tr '\r' '\n' | awk 'NR%25==0 || /resumed|limit|rror|run folder/' | tail -8
  cp /tmp/run_$r/metrics.jsonl /tmp/run_$r/config.json $OUT/run_$r/ 2>/dev/null
done
nvidia-smi --query-gpu=name --format=csv,noheader; date
