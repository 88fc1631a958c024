#!/usr/bin/env bash
# Run every benchmark one after the other and collect the last JSON line of each into bench/results.jsonl.
# Usage: bench/run_all.sh [bench names...]   (default: all). Full logs go to bench/logs/<name>.log.
set -u
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
names=("$@")
[ ${#names[@]} -eq 0 ] && names=(cache sweep fig14 michell2d fig13 fig11 quad planarize fem fig12)
mkdir -p bench/logs
: > bench/results.jsonl
for n in "${names[@]}"; do
  echo "== $n ($(date -u +%H:%M:%S), load $(cut -d' ' -f1 /proc/loadavg))"
  start=$(date +%s)
  "$PY" "bench/$n.py" > "bench/logs/$n.log" 2>&1
  rc=$?
  echo "   rc=$rc in $(( $(date +%s) - start )) s: $(tail -n 1 "bench/logs/$n.log")"
  tail -n 1 "bench/logs/$n.log" >> bench/results.jsonl
done
