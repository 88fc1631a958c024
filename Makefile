# Two commands for a new user:  `make demo` (runs the default example end to end) and `make test`.
# Both create the virtual environment in .venv and install what is needed on first use.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
GRAPH  ?= graphs/demo.json

.PHONY: demo test install fast-path clean-cache

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[test,dask,html]"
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

test: $(STAMP)
	$(BIN)/python -m pytest -q

clean-cache: $(STAMP)
	$(BIN)/nodegraph cache clear
