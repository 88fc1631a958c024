# Two commands for a new user:  `make demo` (runs the default example end to end) and `make test`.
# Both create the virtual environment in .venv and install what is needed on first use, with the exact
# versions of requirements.lock (pip constraints), so a new machine gets what the tests last passed with.
#   make lock         refresh requirements.lock from pyproject.toml's ranges (newest allowed releases)
#   make test-latest  run the tests against the newest allowed releases, in .venv-latest, ignoring the lock
#   make lint         ruff (as in make test), then the function size check scripts/complexity.py
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
LOCK   := requirements.lock
EXTRAS := test,dask,html
GRAPH  ?= graphs/demo.json

.PHONY: demo test lint install fast-path clean-cache lock test-latest

# PIP_CONSTRAINT also pins the build tools (setuptools) of the project's own isolated build
$(STAMP): pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	PIP_CONSTRAINT=$(CURDIR)/$(LOCK) $(BIN)/python -m pip install -q --upgrade pip setuptools
	PIP_CONSTRAINT=$(CURDIR)/$(LOCK) $(BIN)/python -m pip install -q -e ".[$(EXTRAS)]"
	-@scripts/install-fast-path.sh $(BIN)/python
	@touch $(STAMP)

install: $(STAMP)

# the fast sparse Cholesky (CHOLMOD via scikit-sparse); optional, the project works without it
fast-path: $(STAMP)
	scripts/install-fast-path.sh $(BIN)/python

DEMO_OUT ?= out/demo_shell_square

# the default shell end to end: USD scene, report.json, report.md, then a preview PNG of the sized,
# FEM-checked structure (served from the cache the run just filled)
demo: $(STAMP)
	$(BIN)/nodegraph run $(GRAPH) --out $(DEMO_OUT)
	$(BIN)/nodegraph view $(GRAPH) --screenshot $(DEMO_OUT)/preview.png --quiet

# ruff's rules are in pyproject.toml ([tool.ruff]); docs/getting-started.md explains them
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

# no function over 120 lines or above cyclomatic complexity 30 in the engine, the nodes and the viewer
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python scripts/complexity.py --max-lines 120 --max-cc 30 nodegraph nodes viewer

lock:
	PYTHON=$(PYTHON) EXTRAS=$(EXTRAS) scripts/lock.sh

test-latest:
	PYTHON=$(PYTHON) EXTRAS=$(EXTRAS) scripts/test-latest.sh

clean-cache: $(STAMP)
	$(BIN)/nodegraph cache clear
