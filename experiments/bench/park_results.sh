#!/usr/bin/env bash
# Keep the tree that the device tool copies under its 64 MiB limit. It copies the working
# tree (tracked files and untracked ones git does not ignore) plus the carried .whl/
# (~41 MB); with experiments/results/ at 12 MB the total passed 64 MiB on 2026-12-18 and the
# call was refused before starting. No GPU call reads the CPU result folders, so park them
# (delete them from the working tree; git keeps them) before the device calls and restore
# them from git afterwards.
# Usage (from anywhere in the checkout):
#   bash experiments/bench/park_results.sh park      # before the first device call
#   bash experiments/bench/park_results.sh restore   # after the last one (git checkout)
#   bash experiments/bench/park_results.sh size      # MiB that would travel now
# park refuses when experiments/results/ has uncommitted changes (commit them first), so
# restore can take everything back from git and nothing unsaved is lost.
set -euo pipefail
cd "$(dirname "$0")/../.."
R=experiments/results
size() {
  { git ls-files -z | xargs -0 -r stat -c %s 2>/dev/null || true
    [ -d .whl ] && find .whl -type f -printf '%s\n'
    git ls-files -z --others --exclude-standard | xargs -0 -r stat -c %s 2>/dev/null || true
  } | awk '{s += $1} END {printf "%.1f MiB would travel (limit 64)\n", s / 1048576}'
}
case "${1:-}" in
  park)
    if [ -n "$(git status --porcelain -- $R)" ]; then
      echo "park_results: $R has uncommitted changes; commit them first" >&2; exit 1
    fi
    n=0; for d in $R/cpu_*/; do [ -d "$d" ] && rm -rf "$d" && n=$((n + 1)); done
    echo "parked $n CPU result folders (restore: bash $0 restore)"; size ;;
  restore)
    git checkout -- $R && echo "restored $R from git"; size ;;
  size) size ;;
  *) echo "usage: bash $0 park|restore|size" >&2; exit 2 ;;
esac
