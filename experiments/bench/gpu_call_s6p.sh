#!/usr/bin/env bash
# Short GPU call (prepared 2026-12-16 for a session with < 500 s of device time left): the
# planner profile alone (planner_profile.py: HLO kernel census + device trace of 10 control
# steps, 1 robot, paper settings; default, noise in the chain, scoring after the rollout,
# bf16, both), then the same profile with CUDA graphs for whole while loops ($CMDBUF,
# session 10) for the default and bf16_after variants if time remains.
# Run as: timeout 250 bash experiments/bench/gpu_call_s6p.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
set -u
source experiments/bench/gpu_setup.sh || exit 1
run 160 python3 experiments/bench/planner_profile.py --robot go1 --calls 10 --variants default,keys_in_chain,after,bf16,bf16_after --out $OUT/bench/profile
XLA_FLAGS="$CMDBUF" run 75 python3 experiments/bench/planner_profile.py --robot go1 --calls 10 \
  --variants default,bf16_after --out $OUT/bench/profile_cmdbuf
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
