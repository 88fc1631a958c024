"""ExportRhino: the structure as a Rhino .3dm document (metres), for Rhino and Grasshopper users.

A thin wrapper around :func:`nodes.rhino_io.build_3dm` (layers, user text and units are described there
and in docs/rhino.md); like ExportUSD it returns the bytes as a ``File`` record and the engine writes the
file; ``nodegraph run GRAPH --3dm PATH`` copies it to PATH.
"""
from __future__ import annotations

import os

import numpy as np

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output

from .rhino_io import RhinoExportOptions, RhinoIOError, build_3dm, file3dm_bytes

__all__ = ["ExportRhino", "MEDIA_TYPE_3DM"]

#: media type of the File output
MEDIA_TYPE_3DM = "model/vnd.3dm"


def _node_versions() -> dict:
    from nodegraph.registry import default_registry

    return {t: int(cls.version) for t, cls in sorted(default_registry().types().items())}


class ExportRhino(Node):
    type_id = "ExportRhino"
    version = 1
    doc = """Export the structure as a Rhino .3dm file in metres: layers Boundary, Design surface (mesh
    coloured by the dominant principal stress), Panels (one planar mesh face per panel), Members with one
    sub-layer per section (a line per member; optionally pipes as meshes), Supports (points), Deformed
    shape and Buckling mode when the FEM result has them. Every member carries user text: member_id,
    section, outer_diameter_mm, wall_thickness_mm, length_m, axial_force_kN (governing combination when
    the FEM gives one), utilization; the document carries the units, graph name and hash and the node
    versions."""
    inputs = {
        "structure": Input("Structure", doc="members, panels, supports, axial forces"),
        "sizing": Input("Sizing", doc="sections per member", required=False),
        "fem": Input("FEMResult", doc="displacements, member forces, utilization, buckling mode", required=False),
        "field": Input("StressField", doc="design surface and principal stresses", required=False),
        "boundary": Input("Boundary", doc="boundary polygon and edge supports", required=False),
    }
    outputs = {"model": Output("File", doc="the .3dm file (Rhino 8 format)")}
    options = RhinoExportOptions

    def run(self, ctx, structure, sizing, fem, field, boundary, opts):
        import nodegraph

        filename = opts.filename
        if os.path.basename(filename) != filename or not filename.lower().endswith(".3dm"):
            raise NodeError(f"filename must be a bare name ending with .3dm, got {filename!r}", param="filename")
        prov = {"graph_name": opts.graph_name or "unknown", "graph_hash": opts.graph_hash or "unknown",
                "nodegraph_version": nodegraph.__version__, "node_versions": _node_versions()}
        try:
            model = build_3dm(structure, sizing, fem, field, boundary, opts, provenance=prov)
        except RhinoIOError as e:
            raise NodeError(str(e)) from None
        except ValueError as e:
            raise NodeError(str(e), input="fem" if "FEM" in str(e) or "buckling" in str(e) else None) from None
        data = file3dm_bytes(model)
        E = structure["edges"]
        sections = sorted(set(np.asarray(sizing["section"]).astype(str).tolist())) if sizing is not None else []
        metrics = {"members": int(len(E)), "panels": int(len(structure.get("face_offsets", [0])) - 1),
                   "supports": int(np.count_nonzero(structure.get("supported", []))), "sections": len(sections),
                   "bytes": len(data), "has_deformed": fem is not None and fem.get("displacement") is not None,
                   "has_buckling_mode": fem is not None and fem.get("buckling_mode") is not None}
        return {"model": {"name": filename, "data": np.frombuffer(data, np.uint8).copy(),
                          "media_type": MEDIA_TYPE_3DM}}, metrics
