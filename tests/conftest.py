"""Shared fixtures (keep minimal)."""
import os
import sys

import pytest


@pytest.fixture
def toy_registry():
    """A registry holding only the engine's toy node types (nodegraph.toys)."""
    from nodegraph.registry import Registry

    reg = Registry(discover=False)
    reg.load_module("nodegraph.toys")
    return reg


@pytest.fixture
def cli_env(tmp_path):
    """Environment for running the `nodegraph` CLI in a subprocess with the toy nodes and a private cache."""
    env = dict(os.environ)
    env["NODEGRAPH_MODULES"] = "nodegraph.toys"
    env["NODEGRAPH_CACHE_DIR"] = str(tmp_path / "cache")
    return env


NODEGRAPH_EXE = [sys.executable, "-m", "nodegraph.cli"]
