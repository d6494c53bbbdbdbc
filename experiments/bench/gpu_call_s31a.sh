#!/usr/bin/env bash
# GPU call A of session 31 (prepared 2026-12-24): where the internal-model update's 48 ms go.
# Session 30 measured 48.3 ms at 16 x 64 (8,628 kernels) and 41.5 ms at 32 x 32 (4,695): half
# the chain's kernels removed only 14 % of the time, so the batched work over the B x T = 1,024
# frames (depth CNN encoder and decoder, heads, forward and backward) may be most of it.
# Rows, each with a jax.profiler split of the device time into the T-step chains and the
# batched work, and the top kernels (model_update_bench.py --profile):
#   16 x 64 (the paper's), 16 x 32 (half the chain and half the frames), 32 x 32 (half the
#   chain, the same frames), 16 x 64 blind (no depth CNN: its share); at 16 x 64 also the
#   scan body rematerialised (remat_dots: only matmul outputs saved; remat_nothing: nothing
#   saved), which session 14 could only count on the CPU (forward chain 137 -> 64 fusions).
# Run as: timeout 400 bash experiments/bench/gpu_call_s31a.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
set -u
source experiments/bench/gpu_setup.sh || exit 1
M="python3 experiments/bench/model_update_bench.py --repeats 10 --profile 3"
run 150 $M --variants after_scan,remat_dots,remat_nothing --out $OUT/bench/mu_16x64
# for call s31b on this warm machine (it picks the chain remat from these rows)
mkdir -p /tmp/s31a && tar xOf $OUT/results.tar bench/mu_16x64/model_update.json > /tmp/s31a/mu_16x64.json
M="$M --variants after_scan"
run 70 $M --sequences 16 --seq-len 32 --out $OUT/bench/mu_16x32
run 70 $M --sequences 32 --seq-len 32 --out $OUT/bench/mu_32x32
run 70 $M --blind --out $OUT/bench/mu_16x64_blind
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
