#!/usr/bin/env bash
# GPU call B of session 38: where the training iteration's time goes, phase by phase.
# Why: 250k env steps/s needs 0.41 s per iteration on an H100; session 37 measured 0.459 s
# (223k), and from the training run's metrics only "rollout + PPO" (0.289 s, the iterations
# before the model updates start) and "the 10 model updates" (0.170 s) apart. The env alone
# was measured on another day (~0.215 s per 102,400 steps). Before a lever for the missing
# 49 ms is chosen, this times each phase of the default iteration under its own jit in one
# process (iteration_bench.py --phases): the rollout, the env alone replaying the rollout's
# actions (the same env trajectory: tests/experiments/test_iteration_bench.py), the policy
# update (GAE, 5 PPO epochs x 4 minibatches, normaliser) and the model update (append + 10
# updates).
# Prediction (NOTES, session 38): env_replay 0.205-0.225 s; actor + model in the loop 30-50
# ms; policy update 20-40 ms; model update 0.160-0.175 s; the phases' sum 0.46-0.48 s, at
# or above the whole iteration's 0.459.
# Run as: timeout 560 bash experiments/bench/gpu_call_s38b.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
# the default's first iteration took 125 s on a cold cache (session 36); then 13 warm + 8
# timed iterations; then four more programs compile (the rollout ~ the iteration's size)
run 540 python3 experiments/bench/iteration_bench.py --flags "$S32A_FLAGS" --variants default \
  --iterations 8 --phases 5 --out $OUT/bench/iteration_phases
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
