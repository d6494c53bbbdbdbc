#!/usr/bin/env bash
# Session-5 call A (2026-12-16), the levers of session 4 and the cheap rows, each against its
# baseline in this call, on one card:
#   1. Go1 mixed terrain, 4096 envs: per-foot slots (default 3; and 2) vs the shared 6-box
#      window (--tiles.slots-per-foot 0);
#   2. planner, 1 robot, paper settings: default (TF32) vs bf16 matmuls vs bf16 + scoring
#      after the rollout; 1024 robots bf16; the plans' agreement (planner_precision_check.py);
#   3. bipeds on flat ground, 4096 envs (full env and bare physics);
#   4. the paper protocol without the planner, 20 episodes per cell.
# Ran once, 2026-12-16 on an H200, with the gpu_setup.sh of commit 0255b5b (before the
# results archive); results and what timed out: experiments/results/gpu_h200_2026-12-16_s5/.
# The next session's calls are gpu_call_s6{a,b,c,d}.sh.
# Needs .whl/ (carried). About 8 minutes. Fetch $OUT/bench.tgz and $OUT/eval_none.tgz.
set -u
source experiments/bench/gpu_setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
mkdir -p $OUT/bench
EB="$B env --robot go1 --envs 4096 --steps 50 --repeats 3 --terrain mixed --no-bare"
run 70 $EB --out $OUT/bench/env_go1_mixed_perfoot3.json
run 70 $EB --tiles.slots-per-foot 2 --out $OUT/bench/env_go1_mixed_perfoot2.json
run 70 $EB --tiles.slots-per-foot 0 --out $OUT/bench/env_go1_mixed_window.json
P="$B planner --robot go1 --repeats 5"
run 50 $P --robots 1 --out $OUT/bench/planner_1_default.json
run 50 $P --robots 1 --mppi.matmul-precision bf16 --out $OUT/bench/planner_1_bf16.json
run 50 $P --robots 1 --mppi.score-after-rollout --mppi.matmul-precision bf16 --out $OUT/bench/planner_1_after_bf16.json
run 50 $P --robots 1024 --repeats 2 --mppi.matmul-precision bf16 --out $OUT/bench/planner_1024_bf16.json
run 60 python3 experiments/bench/planner_precision_check.py --robots 8 --out $OUT/bench/planner_precision.json
F="--terrain flat --steps 20 --repeats 2"
run 45 $B env --robot cassie --envs 4096 $F --out $OUT/bench/env_cassie_flat.json
run 45 $B env --robot trona1w --envs 4096 $F --out $OUT/bench/env_trona1w_flat.json
tar czf $OUT/bench.tgz -C $OUT bench && rm -rf $OUT/bench
run 110 python3 -m viploco.cli.eval --robot go1 --preset paper --planner none --out /tmp/ev_none
tar czf $OUT/eval_none.tgz --exclude="trace_*_L[1-9].npz" -C /tmp ev_none; ls -la $OUT
echo "=== $(date +%T) done"
