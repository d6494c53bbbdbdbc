set -u
for arm in none residual first_step; do
  case $arm in none) F="--planner none";; residual) F="--planner mppi";; first_step) F="--planner mppi --plan-application first_step";; esac
  echo "=== $arm start $(date -u +%T)"
  /work/venv/bin/viploco-eval --robot go1 --preset smoke --terrain slope --levels 5-7 --episodes 16 --episode-s 20 $F --out /work/scratch/slope/$arm 2>&1 | tr '\r' '\n' | grep -v -i warp | grep "level\|results"
  echo "=== $arm end $(date -u +%T)"
done
