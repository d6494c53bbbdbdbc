#!/usr/bin/env bash
# GPU call 1: flat-ground env throughput (issue 2) + physics sweeps for the terrain design.
set -u
source experiments/bench/gpu_setup.sh || exit 1
B="python3 -m viploco.cli.bench env --steps 50 --repeats 3"
timeout 300 $B --robot go1 --envs 1024,4096,16384 --out $OUT/env_go1_flat.json 2>&1 | grep -v -i warp
timeout 100 $B --robot go1 --envs 4096 --no-bare --physics.solver-iterations 1 --out $OUT/sweep_go1_iter1.json 2>&1 | grep -v -i warp
timeout 100 $B --robot go1 --envs 4096 --no-bare --physics.terrain-slots 6 --out $OUT/sweep_go1_k6.json 2>&1 | grep -v -i warp
timeout 100 $B --robot go1 --envs 4096 --no-bare --physics.terrain-slots 6 --physics.no-collide-penalty-bodies --out $OUT/sweep_go1_k6_nopen.json 2>&1 | grep -v -i warp
