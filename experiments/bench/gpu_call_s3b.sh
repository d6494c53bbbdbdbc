#!/usr/bin/env bash
# Session-3 call B: continue the Go1 run of call A if this machine still holds it (warm),
# else use the bundle carried back from call A; then evaluate with and without the planner
# on the paper protocol (6 terrains x levels 0-9 x 20 episodes).
# Env: EVAL_PLANNERS (default "none mppi"), TRAIN_FLAGS (the flags call A trained with: --resume needs the same config), TRAIN_S (seconds of extra training, 0 = none), EVAL_EXTRA (extra viploco-eval flags
# for the mppi run), POLICY (bundle path when not warm; on a fresh machine e.g.
# POLICY=src/viploco/assets/go1_policy, the built-in H100-trained bundle).
set -u
source experiments/bench/gpu_setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache
POL=${POLICY:-/tmp/run_go1/policy}
if [ -d /tmp/run_go1/checkpoints ] && [ "${TRAIN_S:-0}" -gt 0 ]; then
  echo "=== $(date +%T) warm: resuming Go1 for ${TRAIN_S}s"
  python3 -m viploco.cli.train --robot go1 --preset quick --iterations 100000 ${TRAIN_FLAGS:-} \
    --train.checkpoint-every 25 --no-tensorboard --time-limit-s $TRAIN_S --resume /tmp/run_go1 2>&1 \
    | grep -v -i "import warp\|mujoco_warp" | tr '\r' '\n' | awk 'NR%20==0 || /resumed|limit|rror|run folder/' | tail -20
  tar czf $OUT/go1_run.tgz -C /tmp/run_go1 policy config.json metrics.jsonl
  POL=/tmp/run_go1/policy
fi
echo "=== policy: $POL"; cat $POL/policy_bundle.json; echo
E="python3 -m viploco.cli.eval --robot go1 --checkpoint $POL --preset paper"
# EVAL_PLANNERS="mppi" skips the no-planner half (the built-in policy's is committed:
# experiments/results/cpu_go1_eval_paper/none, run on CPU 2026-12-16).
for pl in ${EVAL_PLANNERS:-none mppi}; do
  if [ "$pl" = none ]; then run ${EVAL_NONE_S:-200} $E --planner none --out /tmp/ev_none
  else run ${EVAL_MPPI_S:-300} $E --planner mppi ${EVAL_EXTRA:-} --out /tmp/ev_mppi; fi
done
tar czf $OUT/eval.tgz -C /tmp ev_none ev_mppi 2>/dev/null; ls -la $OUT
echo "=== $(date +%T) done"
