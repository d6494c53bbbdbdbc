set -u
for arm in none mppi mppi_r01; do
  case $arm in none) F="--planner none";; mppi) F="--planner mppi";; mppi_r01) F="--planner mppi --mppi.max-correction 0.1";; esac
  echo "=== $arm start $(date -u +%T)"
  /work/venv/bin/viploco-eval --robot go1 --preset smoke --checkpoint /tmp/p37/policy --terrain stairs_up --levels 5-7 --episodes 16 --episode-s 20 $F --out /work/s37/plan/$arm 2>&1 | grep -v -i warp
  echo "=== $arm end $(date -u +%T)"
done
