#!/usr/bin/env bash
# GPU call A of session 39 (prepared in session 38): each phase of the default training
# iteration profiled alone, to choose a lever for the 41 ms between 0.451 s per iteration
# (227k env steps/s, H100, session 38) and 250k (0.410 s).
# Session 38 timed the phases (rollout 0.240 s: env 0.211, actor + model in the loop 0.029;
# policy update 0.039; model updates 0.180) and costed the two update phases
# (phase_flops.py: 1.8 and 2.1 TFLOP per iteration, i.e. ~46 and ~12 TFLOP/s sustained).
# This adds, per phase, the device's busy time, kernels per call and the 15 kernels with the
# most time (iteration_bench.py --phases 5 --trace 2).
# Prediction (NOTES, session 38, "Next GPU session"): the policy update's busy time >= 80 % of its 39 ms, its
# top kernels GEMMs (cuBLAS/cutlass) for >= 50 % of it; the model update busy 80-90 % of its
# 18 ms per update, no single kernel above 10 % of it.
# Run as: timeout 560 bash experiments/bench/gpu_call_s39a.sh 2>&1 | tee $OUT/log.txt
#   (carry .whl). Comes back as $OUT/results.tar.
# Ran in session 39 (01:10-01:16 UTC, H100) as written; a record now (tests/test_gpu_calls.py
#   RAN): experiments/results/gpu_h100_2026-12-25_s39/bench/iteration_phases_trace/.
set -u
source experiments/bench/gpu_setup.sh || exit 1
run 540 python3 experiments/bench/iteration_bench.py --flags "$S32A_FLAGS" --variants default \
  --iterations 8 --phases 5 --trace 2 --out $OUT/bench/iteration_phases_trace
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
