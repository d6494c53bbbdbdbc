#!/usr/bin/env bash
# GPU call C of session 31 (prepared 2026-12-24): the decoder's transposed convolutions as
# stride-1 convolutions + pixel shuffle (networks.subpixel_conv_transpose), measured.
#   depth_cnn_bench.py: each transposed convolution's forward and gradient, dilated (the
#   old form) against subpixel, 1,024 frames; then one model update at 16 x 64 with the new
#   decoder (remat_none, remat_dots: the chain as in s31a's after_scan and remat_dots rows),
#   to compare with s31a's 50.7 / 47.0 ms, and remat_dots_dilated (the old decoder: the
#   same-card baseline, added in session 32 in case the call gets another card than s31a's).
# MU_VARIANTS: the model_update_bench variants (default remat_none,remat_dots,remat_dots_dilated).
# Run as: timeout 220 bash experiments/bench/gpu_call_s31c.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
set -u
source experiments/bench/gpu_setup.sh || exit 1
run 50 python3 experiments/bench/depth_cnn_bench.py --out $OUT/bench/depth_cnn
run 140 python3 experiments/bench/model_update_bench.py --repeats 10 --variants ${MU_VARIANTS:-remat_none,remat_dots,remat_dots_dilated} --out $OUT/bench/mu_16x64_subpixel
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
