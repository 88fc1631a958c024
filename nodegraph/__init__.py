"""nodegraph: a headless dataflow graph engine (the engine knows nothing of geometry).

Python API (mirrors the CLI)::

    import nodegraph
    g = nodegraph.load_graph("graphs/example.json")
    result = nodegraph.run(g, overrides={"mesh.edge_length": 0.1}, targets=["mesh"], out_dir="out/x")
    result.outputs["mesh"]; result.report["nodes"]["mesh"]["cache"]; result.node_outputs["b"]["boundary"]

``nodegraph.testing.run_node(NodeCls, inputs, params)`` runs one node for unit tests.
"""
__version__ = "0.1.0"

from .api import RunResult, load_graph, plan, run, validate_graph  # noqa: E402
from .registry import Registry, default_registry, register  # noqa: E402

__all__ = ["load_graph", "validate_graph", "plan", "run", "RunResult", "Registry", "default_registry", "register",
           "__version__"]
