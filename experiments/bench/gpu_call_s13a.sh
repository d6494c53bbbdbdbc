#!/usr/bin/env bash
# GPU call A of session 13 (prepared 2026-12-17; session 14 added two variants): the
# internal-model update in its four forms (model_update_bench.py: everything in the scan,
# prior heads after it, also the posterior's noise drawn ahead, and that rematerialised; one
# process, paper sizes, 16 x 64), then issue 4's Go1 training run (gpu_call_s10t.sh) for the rest of the call.
# Run as: timeout 580 bash experiments/bench/gpu_call_s13a.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). CALL_S: the seconds this command may run (default 575).
set -u
CALL_S=${CALL_S:-575}
source experiments/bench/gpu_setup.sh || exit 1
run 200 python3 experiments/bench/model_update_bench.py --repeats 10 --out $OUT/bench/model_update
CALL_S=$((CALL_S - SECONDS)) bash experiments/bench/gpu_call_s10t.sh
