#!/usr/bin/env bash
# Session-5 call B/C (2026-12-16): the paper protocol WITH the planner (built-in Go1 policy,
# the paper's MPPI settings, 20 episodes per cell, full-contact physics) for the levels in
# LEVELS (default 0-4; call C: LEVELS=5-9), six terrains: 6 x 5 x 20 = 600 parallel robots,
# ~1.1 s per planner call at TF32 and 200 calls per 20 s episode. Cell keys are
# fold_in(seed, type, level), so the two halves together are the full protocol.
# EPISODES (default 20) sets the episodes per cell. GO1_ROWS=1 first adds Go1 flat at 1024
# and 16384 envs (issue 2's rows).
# Needs .whl/ (carried). About 5-6 minutes. Fetch $OUT/eval_mppi_<LEVELS>.tgz (+ bench.tgz).
set -u
source experiments/bench/gpu_setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
L=${LEVELS:-0-4}
if [ "${GO1_ROWS:-0}" = 1 ]; then
  mkdir -p $OUT/bench; F="--terrain flat --steps 20 --repeats 2 --no-bare"
  run 40 $B env --robot go1 --envs 1024 $F --out $OUT/bench/env_go1_flat_1024.json
  run 50 $B env --robot go1 --envs 16384 $F --out $OUT/bench/env_go1_flat_16384.json
  tar czf $OUT/bench.tgz -C $OUT bench && rm -rf $OUT/bench
fi
run ${EVAL_MPPI_S:-480} python3 -m viploco.cli.eval --robot go1 --preset paper --planner mppi \
  --episodes ${EPISODES:-20} --levels $L --out /tmp/ev_mppi_$L
tar czf $OUT/eval_mppi_$L.tgz --exclude="trace_*_L[1-9].npz" -C /tmp ev_mppi_$L; ls -la $OUT
echo "=== $(date +%T) done"
