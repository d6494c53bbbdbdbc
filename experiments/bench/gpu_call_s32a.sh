#!/usr/bin/env bash
# GPU call A of session 32 (prepared 2026-12-24): one machine start for two planned calls,
# because starts were scarce this session (seven calls without a machine by 10:11 UTC). First
# gpu_call_s31c.sh with two update rows (remat_dots and remat_dots_dilated, ~150 s with the
# decoder bench), then gpu_call_s10t.sh (the Go1 training) for the rest of CALL_S.
# TRAIN_FLAGS as for gpu_call_s10t.sh.
# Run as: CALL_S=585 TRAIN_FLAGS="..." timeout 595 bash experiments/bench/gpu_call_s32a.sh
#   2>&1 | tee $OUT/log.txt  (carry .whl). Comes back as both scripts' files:
#   $OUT/results.tar (the benchmarks) and $OUT/run_go1/ (the training).
set -u
START=$SECONDS
CALL_S=${CALL_S:-585}
MU_VARIANTS=remat_dots,remat_dots_dilated timeout 200 bash experiments/bench/gpu_call_s31c.sh
CALL_S=$((CALL_S - (SECONDS - START))) bash experiments/bench/gpu_call_s10t.sh
