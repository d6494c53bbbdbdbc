#!/usr/bin/env bash
# GPU call T (prepared 2026-12-17, session 10): issue 4's evidence run. Go1, the default
# config (full-size internal model and networks, 4096 envs, curriculum mix, feet-only solver
# contacts), trained for as long as one call allows (~9 min including the ~70 s compile).
# The built-in Go1 policy had 3.8 min; this run's bundle can replace it.
# Run as: timeout 580 bash experiments/bench/gpu_call_s10t.sh 2>&1 | tee $OUT/log.txt
# (carry .whl). Comes back under $OUT/run_go1/: metrics.jsonl (copied every 30 s while it
# trains, so a call stopped at its limit keeps the curve so far), config.json, policy.tar (the
# bundle, written when the time limit ends the run; packed, because the device tool returns
# at most 16 folder levels and the bundle's orbax weights sit deeper: session 26 lost them)
# and nvidia-smi's memory at the end. Unpack with `tar xf policy.tar` (gives policy/).
# CALL_S: the seconds this command may run (default 575). TRAIN_FLAGS: extra viploco-train
# flags (the recommended x options, sessions 26-27: "--model.x-stop-gradient
# --model.estimator-zero-init --model.estimator-nominal-bias --model.com-loss-normalized").
# Since session 43 those options (and --model.prior-semi-implicit) are the defaults: with
# TRAIN_FLAGS empty the run is the default config.
# BENCH_FIRST: robots whose flat-ground env row (4096 envs, `viploco-bench env`, at most
# 120 s each: Cassie's compile outlasted 50 s in session 26) runs before the training, on
# the same card and inside CALL_S (session 27: "cassie", the row issue 2 still lacks); the
# rows come back in $OUT/results.tar.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-575}
START=$SECONDS
for r in ${BENCH_FIRST:-}; do
  run 120 $B env --robot $r --envs 4096 --steps 40 --repeats 2 --terrain flat --out $OUT/bench/env_${r}_flat.json
done
R=/tmp/run_go1
mkdir -p $OUT/run_go1
( while sleep 30; do [ -f $R/metrics.jsonl ] && cp $R/metrics.jsonl $OUT/run_go1/; done ) &
COPIER=$!
# the run stops itself at the limit (checkpoint + policy bundle); 35 s are kept for that and
# for the copies below
LIMIT=$((CALL_S - (SECONDS - START) - 35))
echo "=== $(date +%T) training for ${LIMIT}s"
python3 -m viploco.cli.train --robot go1 --preset quick --iterations 100000 \
  --train.checkpoint-every 100 --no-tensorboard --time-limit-s $LIMIT --out $R ${TRAIN_FLAGS:-} 2>&1 \
  | grep -v -i "import warp\|mujoco_warp" | tr '\r' '\n' \
  | awk 'NR%25==0 || /resumed|limit|rror|run folder|policy/' | tail -40
kill $COPIER 2>/dev/null
cp $R/metrics.jsonl $R/config.json $OUT/run_go1/ 2>/dev/null
[ -d $R/policy ] && tar cf $OUT/run_go1/policy.tar -C $R policy
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv,noheader | tee $OUT/run_go1/gpu.txt
du -sh $OUT/run_go1/*; echo "=== $(date +%T) done"
