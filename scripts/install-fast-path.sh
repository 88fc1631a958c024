#!/usr/bin/env bash
# Best effort: install CHOLMOD (scikit-sparse 0.4.16 against Debian's SuiteSparse, with OpenBLAS).
# Never fails the caller: without it the solver falls back to scipy's splu in symmetric mode.
PY="${1:-.venv/bin/python}"
if "$PY" -c "import sksparse.cholmod" 2>/dev/null; then echo "fast path: CHOLMOD already installed"; exit 0; fi
if [ ! -f /usr/include/suitesparse/cholmod.h ]; then
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = "0" ]; then
    echo "fast path: installing libsuitesparse-dev libopenblas0-pthread (apt)"
    timeout 300 apt-get install -y -q libsuitesparse-dev libopenblas0-pthread >/dev/null 2>&1 \
      || { timeout 300 apt-get update -q >/dev/null 2>&1 && timeout 300 apt-get install -y -q libsuitesparse-dev libopenblas0-pthread >/dev/null 2>&1; } \
      || echo "fast path: apt-get failed; continuing without CHOLMOD"
  fi
fi
if [ -f /usr/include/suitesparse/cholmod.h ]; then
  "$PY" -m pip install -q "scikit-sparse==0.4.16" && echo "fast path: CHOLMOD installed" \
    || echo "fast path: scikit-sparse did not build; continuing with scipy splu"
else
  echo "fast path: SuiteSparse headers not available; continuing with scipy splu (slower)"
fi
exit 0
