set -u
for arm in mppi_h1 mppi_nocons; do
  case $arm in mppi_h1) F="--planner mppi --mppi.horizon 1";; mppi_nocons) F="--planner mppi --mppi.no-use-constraints";; esac
  echo "=== $arm start $(date -u +%T)"
  /work/venv/bin/viploco-eval --robot go1 --preset smoke --checkpoint /tmp/p37/policy --terrain stairs_up --levels 5-7 --episodes 16 --episode-s 20 $F --out /work/s37/plan/$arm 2>&1 | grep -v -i warp
  echo "=== $arm end $(date -u +%T)"
done
