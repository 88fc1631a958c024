#!/usr/bin/env bash
# Refresh requirements.lock: the newest releases that pyproject.toml's ranges allow, installed into a
# scratch virtual environment (.venv-lock) and frozen to exact versions. `make` installs from the lock
# (as pip constraints), so every new machine gets the versions the tests last passed with.
# Run `make test` after refreshing, and commit the lock only if it passes.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
EXTRAS="${EXTRAS:-test,dask,html}"
VENV="${LOCK_VENV:-.venv-lock}"
OUT="${LOCK_FILE:-requirements.lock}"
"$PY" -m venv --clear "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip setuptools
"$VENV/bin/python" -m pip install -q -e ".[$EXTRAS]"   # editable: leaves no build/ folder
tmp="$(mktemp "$OUT.XXXXXX")"
{
  echo "# Exact versions the test suite passed with: pip constraints for 'make' (pip install -c $OUT)."
  echo "# Made by 'make lock' (scripts/lock.sh) from pyproject.toml's ranges and extras [$EXTRAS]"
  echo "# on $("$VENV/bin/python" -c 'import platform; print(f"Python {platform.python_version()}, {platform.system()} {platform.machine()}")')."
  "$VENV/bin/python" -m pip freeze --all --exclude nodegraph | LC_ALL=C sort -f
} > "$tmp"
mv "$tmp" "$OUT"
echo "wrote $OUT ($(grep -vc '^#' "$OUT") packages)"
