#!/usr/bin/env bash
# Run the test suite against the newest releases that pyproject.toml allows, ignoring the lock, in a
# separate virtual environment (.venv-latest). An upstream release that breaks the project shows up
# here as a failing run (and the packages that differ from the lock are listed first), while
# `make test` keeps installing the locked versions.
set -uo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-python3}"
EXTRAS="${EXTRAS:-test,dask,html}"
VENV="${LATEST_VENV:-.venv-latest}"
"$PY" -m venv "$VENV" || exit 2
"$VENV/bin/python" -m pip install -q --upgrade pip setuptools || exit 2
"$VENV/bin/python" -m pip install -q --upgrade --upgrade-strategy eager -e ".[$EXTRAS]" || {
  echo "test-latest: the newest releases do not install together (see pip's message above)"; exit 2; }
scripts/install-fast-path.sh "$VENV/bin/python"
echo "test-latest: packages newer than requirements.lock:"
"$VENV/bin/python" - <<'PY'
import re
from importlib.metadata import distributions
lock = {}
for line in open("requirements.lock"):
    m = re.match(r"^([A-Za-z0-9_.\-]+)==(\S+)", line)
    if m:
        lock[m.group(1).lower().replace("_", "-")] = m.group(2)
newer = 0
for d in sorted(distributions(), key=lambda d: d.metadata["Name"].lower()):
    name = d.metadata["Name"].lower().replace("_", "-")
    if name in lock and lock[name] != d.version:
        print(f"  {name}: {lock[name]} -> {d.version}")
        newer += 1
print(f"  ({newer} package(s))" if newer else "  (none: the lock is current)")
PY
"$VENV/bin/python" -m pytest -q "$@"
rc=$?
[ $rc -eq 0 ] && echo "test-latest: PASS with the newest releases" \
             || echo "test-latest: FAIL with the newest releases (exit $rc); 'make test' still uses the lock"
exit $rc
