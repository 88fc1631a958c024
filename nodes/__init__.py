"""The node library: material-minimizing structures after Kilian, Pellis, Wallner, Pottmann (2017).

``NODE_MODULES`` lists the modules whose :class:`nodegraph.node.Node` subclasses form the catalogue;
the engine finds this package through the ``nodegraph.nodes`` entry point.
"""
from . import records  # noqa: F401  (registers the record port types)

NODE_MODULES = [
    "nodes.boundary",
    "nodes.airy",
    "nodes.formstress.node",
    "nodes.quad.node",
    "nodes.planarize.node",
    "nodes.truss2d",
    "nodes.fem",
    "nodes.sizing",
    "nodes.export_usd",
    "nodes.export_rhino",
    "nodes.solids",
]
