#!/usr/bin/env bash
# GPU call B (prepared 2026-12-18, session 19): the two new baselines at full size on the
# curriculum mix, Go1, 4096 envs, the default config otherwise: HIM-Loco (its estimator at
# the paper's sizes: 32 prototypes, 16-d latent, 6-step history) and PIP-Loco (a blind
# internal model), each for half of the call, so that the first GPU learning curves of both
# sit beside VIP-Loco's (gpu_call_s10t.sh) on one card. Only after issue 4's own run.
# Run as: CALL_S=<s> timeout <s+10> bash experiments/bench/gpu_call_s19b.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Comes back under $OUT/run_him/ and $OUT/run_pip/: metrics.jsonl (copied every
# 30 s), config.json, policy.tar (the bundle, written when the time limit ends a run; packed,
# because the device tool returns at most 16 folder levels; `tar xf policy.tar` gives policy/).
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-575}
START=$SECONDS
train_arm() {  # NAME SECONDS FLAGS...: one time-limited run, its files copied as it goes
  local name=$1 limit=$2; shift 2
  local r=/tmp/run_$name; mkdir -p $OUT/run_$name
  ( while sleep 30; do [ -f $r/metrics.jsonl ] && cp $r/metrics.jsonl $OUT/run_$name/; done ) &
  local copier=$!
  echo "=== $(date +%T) $name for ${limit}s: $*"
  python3 -m viploco.cli.train --robot go1 --preset quick --iterations 100000 \
    --train.checkpoint-every 100 --no-tensorboard --time-limit-s $limit --out $r "$@" 2>&1 \
    | grep -v -i "import warp\|mujoco_warp" | tr '\r' '\n' \
    | awk 'NR%25==0 || /resumed|limit|rror|run folder|policy/' | tail -20
  kill $copier 2>/dev/null
  cp $r/metrics.jsonl $r/config.json $OUT/run_$name/ 2>/dev/null
  [ -d $r/policy ] && tar cf $OUT/run_$name/policy.tar -C $r policy
}
HALF=$(( (CALL_S - (SECONDS - START) - 40) / 2 ))
train_arm him $HALF --train.feature none --networks.history-encoder him --env.history-length 6
LEFT=$(( CALL_S - (SECONDS - START) - 20 ))
train_arm pip $LEFT --model.no-use-depth
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv,noheader | tee $OUT/gpu.txt
echo "=== $(date +%T) done"
