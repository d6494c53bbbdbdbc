#!/usr/bin/env bash
# Short GPU call (prepared 2026-12-17, session 15; rows in priority order, ~400 s in all): the
# H100 rows that issues 2 and 3 still lack, in priority order. Go1 on the curriculum mix
# with the default 3 terrain slots per foot (issue 3's H100 row; the H200 gave 461,896),
# then flat ground for Go1 at 1024/4096/16384 envs and Cassie and TronA1-W at 4096 (issue
# 2), then the GPU kernel census of the env wrapper (env_census.py: full env vs bare physics,
# auto-reset select of the integration state vs every leaf, session 15). Every row is
# written as soon as it ends; a call stopped at its limit keeps them.
# Run as: timeout 420 bash experiments/bench/gpu_call_s15.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Fetch $OUT/results.tar and $OUT/log.txt.
set -u
source experiments/bench/gpu_setup.sh || exit 1
run 70 $B env --robot go1 --envs 4096 --steps 50 --repeats 3 --terrain mixed --out $OUT/bench/env_go1_mixed.json
run 60 $B env --robot go1 --envs 4096 --steps 40 --repeats 2 --terrain flat --out $OUT/bench/env_go1_flat.json
run 90 $B env --robot cassie --envs 4096 --steps 40 --repeats 2 --terrain flat --out $OUT/bench/env_cassie_flat.json
run 90 $B env --robot trona1w --envs 4096 --steps 40 --repeats 2 --terrain flat --out $OUT/bench/env_trona1w_flat.json
run 90 $B env --robot go1 --envs 1024,16384 --steps 40 --repeats 2 --terrain flat --out $OUT/bench/env_go1_flat_1k_16k.json
run 90 python3 experiments/bench/env_census.py --robot go1 --out $OUT/bench/env_census
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
