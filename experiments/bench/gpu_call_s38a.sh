#!/usr/bin/env bash
# GPU call A of session 38 (prepared 2026-12-24 in session 37): does `viploco-eval
# --deterministic` (XLA's --xla_gpu_deterministic_ops=true) make a GPU evaluation repeat
# itself, and what does it cost? Session 37 ran one no-planner command (levels 5-9, 600
# episodes) twice on one H100: success moved by up to 15 points in a cell, returns by up to
# 4.1, pooled 0.457 against 0.467 (experiments/results/gpu_h100_2026-12-24_s37/).
# Four processes of the same command, the built-in policy: default, deterministic, default,
# deterministic. The first of each kind compiles (its flags are part of the cache key); the
# second finds the program in the persistent cache, so the cost is the wall time of the
# second default against the second deterministic run.
# Prediction: the two deterministic runs identical in all 30 cells, the two default runs
# not; the deterministic run +10 to +100 % wall time (MJX's scatter-adds become sorted
# scatters), pooled success within sampling noise of the default's.
# Run as: timeout 420 bash experiments/bench/gpu_call_s38a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
E="python3 -m viploco.cli.eval --robot go1 --preset paper --episodes 20 --levels 5-9 --planner none"
for tag in default1 det1 default2 det2; do
  F=""; case $tag in det*) F=--deterministic;; esac
  S=$SECONDS
  run 150 $E $F --out /tmp/ev_$tag
  echo "=== $tag: $((SECONDS - S)) s wall"
  keep_eval /tmp/ev_$tag
done
run 60 python3 experiments/bench/eval_repeat.py /tmp/ev_default1 /tmp/ev_default2 /tmp/ev_det1 \
  /tmp/ev_det2 --out $OUT/bench/eval_repeat.json
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
