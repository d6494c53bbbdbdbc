#!/usr/bin/env bash
# Fetch the wheels the GPU machine's image lacks into .whl/ (git-ignored; carried with
# `carry: [".whl"]` and installed by gpu_setup.sh). A new checkout has no .whl/: run this
# once, here, before the first device call. The versions are the set seen working with the
# image's jax 0.11.2 / Python 3.12 (2026-12-16/17); keep one version of each.
# Usage: bash experiments/bench/fetch_wheels.sh   (from the repo root; ~41 MB)
# With the wheels the travelling tree is just over the device's 64 MiB limit (2026-12-18):
# run `bash experiments/bench/park_results.sh park` before the device calls, `restore` after.
set -euo pipefail
cd "$(dirname "$0")/../.."
mkdir -p .whl
grep -qx '/.whl/' .git/info/exclude 2>/dev/null || echo /.whl/ >> .git/info/exclude
WHEELS=(mujoco==3.17.0 mujoco-mjx==3.17.0 trimesh==5.2.5 glfw==2.11.1 tyro==1.0.17
        docstring_parser==0.18.0 typeguard==4.7.0 tensorboardX==2.6.5
        tfp-nightly==0.26.0.dev20261128 dm-tree==0.1.10 gast==0.7.0 decorator==5.3.2
        distrax==0.1.9)
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
  --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
  --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
  --platform manylinux1_x86_64 -d .whl "${WHEELS[@]}"
ls .whl | wc -l | xargs echo "wheels in .whl:"
