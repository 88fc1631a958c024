#!/usr/bin/env bash
# Run every benchmark one after the other and collect the last JSON line of each into bench/results.jsonl
# (a bench's earlier line is replaced).
# Usage: bench/run_all.sh [bench names...]   (default: all). Full logs go to bench/logs/<name>.log.
set -u
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
names=("$@")
[ ${#names[@]} -eq 0 ] && names=(cache sweep fig14 michell2d fig13 fig11 quad planarize fem fig12 robustness)
mkdir -p bench/logs
touch bench/results.jsonl
for n in "${names[@]}"; do
  echo "== $n ($(date -u +%H:%M:%S), load $(cut -d' ' -f1 /proc/loadavg))"
  start=$(date +%s)
  "$PY" "bench/$n.py" > "bench/logs/$n.log" 2>&1
  rc=$?
  echo "   rc=$rc in $(( $(date +%s) - start )) s: $(tail -n 1 "bench/logs/$n.log")"
  # replace this bench's line in results.jsonl, keep the others
  grep -v "\"bench\": \"$n\"" bench/results.jsonl > bench/results.jsonl.tmp || true
  tail -n 1 "bench/logs/$n.log" >> bench/results.jsonl.tmp && mv bench/results.jsonl.tmp bench/results.jsonl
done
