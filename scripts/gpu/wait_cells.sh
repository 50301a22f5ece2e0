#!/usr/bin/env bash
# Wait for a detached scripts/gpu/run_cells.sh (DETACH=1) writing to OUT, at most SECONDS:
#   bash scripts/gpu/wait_cells.sh OUT SECONDS
# returns as soon as it has ended (its $OUT/done), with its exit status, else after SECONDS with
# status 4 (still running); prints the end of its results.log either way.
set -u
OUT=$1
SECONDS_MAX=$2
T0=$(date +%s)
until [ -e "$OUT/done" ] || [ $(($(date +%s) - T0)) -ge "$SECONDS_MAX" ]; do sleep 5; done
tail -n "${LINES:-25}" "$OUT/results.log" 2>/dev/null | grep -v "it/s\]"
if [ -e "$OUT/done" ]; then
  echo "run_cells.sh ended (exit $(cat "$OUT/done")) after waiting $(($(date +%s) - T0)) s"
  exit "$(cat "$OUT/done")"
fi
echo "run_cells.sh still running after waiting ${SECONDS_MAX} s"
exit 4
