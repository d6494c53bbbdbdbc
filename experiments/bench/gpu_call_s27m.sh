#!/usr/bin/env bash
# GPU call M of session 27 (prepared 2026-12-23): the paper protocol (20 episodes per
# terrain x level cell) on the policy that gpu_call_s10t.sh has just trained on this warm
# machine, for the levels in LEVELS (default 0-4): with MPPI at the paper's settings first,
# then without the planner on the same levels with the time left. MPPI goes first because
# only it needs the GPU: the no-planner arm of a returned policy also runs on a CPU (about
# 2 min per level there), while MPPI takes ~78 s per level of 120 robots here (session 26).
# Cell keys are fold_in(seed, type, level), so two calls (LEVELS=0-4, LEVELS=5-9) on one
# policy make the protocol's levels 0-9 exactly.
# Policy: /tmp/run_go1/policy when this machine trained it; else POLICY_TAR (a carried
# policy.tar from gpu_call_s10t.sh, unpacked to /tmp/run_go1); else the built-in one
# (`go1_policy` in gpu_setup.sh; the log says which). BUILTIN=1: the built-in one, always.
# EVAL_FLAGS: extra viploco-eval flags for both arms (e.g. "--mppi.no-use-constraints").
# NONE_ARM=0: no no-planner arm (when that arm of the policy already exists, e.g. from a CPU).
# Run as: CALL_S=540 timeout 550 bash experiments/bench/gpu_call_s27m.sh 2>&1 | tee $OUT/log.txt
# (carry .whl, and POLICY_TAR's file when the machine may be a fresh one). Fetch
# $OUT/results.tar and $OUT/log.txt.
set -u
source experiments/bench/gpu_setup.sh || exit 1
CALL_S=${CALL_S:-575}
LEVELS=${LEVELS:-0-4}
START=$SECONDS
go1_policy
E="python3 -m viploco.cli.eval --robot go1 --preset paper --episodes 20 $CK ${EVAL_FLAGS:-}"
TAG=${LEVELS/-/_}
LEFT=$((CALL_S - (SECONDS - START) - 20))
# An MPPI arm cut by its limit returns nothing (session 35: 3 levels in 258 s): skip it.
NEED=$(mppi_seconds $LEVELS)
if [ $LEFT -lt $NEED ]; then
  echo "=== skipped: MPPI on levels $LEVELS needs ~$NEED s, $LEFT s left (fewer LEVELS or more CALL_S)"
else
  run $LEFT $E --planner mppi --levels $LEVELS --out /tmp/ev_mppi_L$TAG
  keep_eval /tmp/ev_mppi_L$TAG
fi
LEFT=$((CALL_S - (SECONDS - START) - 10))
if [ "${NONE_ARM:-1}" = 1 ] && [ $LEFT -ge 40 ]; then
  run $LEFT $E --planner none --levels $LEVELS --out /tmp/ev_none_L$TAG
  keep_eval /tmp/ev_none_L$TAG
fi
tar tf $OUT/results.tar; echo "=== $(date +%T) done"
