#!/usr/bin/env bash
# Next GPU session, call C (prepared 2026-12-16): the paper protocol without the planner on
# the same card as calls A/B (1200 robots, ~1-2 min), then the rows issue 2 still lacks:
# Cassie and TronA1-W on flat ground (4096 envs, full env and bare physics), Go1 flat at
# 1024 and 16384 envs. The limits allow for compilation on a cold cache (the 2026-12-16
# H200 needed more than 45 s for the biped benchmarks).
# Run as: timeout 580 bash experiments/bench/gpu_call_s6c.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
set -u
source experiments/bench/gpu_setup.sh || exit 1
run 160 python3 -m viploco.cli.eval --robot go1 --preset paper --episodes 20 --planner none \
  --out /tmp/ev_none; keep_eval /tmp/ev_none
F="--terrain flat --steps 20 --repeats 2"
run 100 $B env --robot cassie --envs 4096 $F --out $OUT/bench/env_cassie_flat.json
run 90 $B env --robot trona1w --envs 4096 $F --out $OUT/bench/env_trona1w_flat.json
run 80 $B env --robot go1 --envs 1024 $F --no-bare --out $OUT/bench/env_go1_flat_1024.json
run 90 $B env --robot go1 --envs 16384 $F --no-bare --out $OUT/bench/env_go1_flat_16384.json
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
