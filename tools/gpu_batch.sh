#!/usr/bin/env bash
# One device call: set up (or reuse) the sites, then run gpu_run.sh sections within a time budget.
#   bash tools/gpu_batch.sh [--old] SECTION...      (logs tarred into $OUT/logs_<first section>.tgz)
REAL=${OUT:-/tmp/out}; T0=$(date +%s); BUDGET=${BUDGET:-570}
export OUT=/tmp/o; mkdir -p "$OUT" "$REAL"
OLD=0; [ "$1" = "--old" ] && { OLD=1; shift; }
if [ -d /tmp/site/canonforms ]; then echo "site kept"; else . tools/gpu_setup.sh > "$OUT/setup.log" 2>&1; tail -3 "$OUT/setup.log"; fi
if [ $OLD = 1 ] && [ ! -d /tmp/site_old/canonforms ]; then SRC=.old SITE=/tmp/site_old . tools/gpu_setup.sh > "$OUT/setup_old.log" 2>&1; tail -1 "$OUT/setup_old.log"; fi
lscpu | grep "Model name"; nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
echo "setup done at $(( $(date +%s) - T0 )) s"
for s in "$@"; do
  left=$(( BUDGET - ($(date +%s) - T0) )); [ $left -lt 25 ] && { echo "skip $s (budget)"; continue; }
  timeout $left bash tools/gpu_run.sh $s 2>&1 | tail -30
done
tar czf "$REAL/logs_$1.tgz" --exclude=cache -C /tmp o; echo "total $(( $(date +%s) - T0 )) s"
