"""ExportRhino: the structure as a Rhino .3dm document (metres), for Rhino and Grasshopper users.

A thin wrapper around :func:`nodes.rhino_io.build_3dm` (layers, user text and units are described there
and in docs/rhino.md); like ExportUSD it returns the bytes as a ``File`` record and the engine writes the
file; ``nodegraph run GRAPH --3dm PATH`` copies it to PATH.
"""
from __future__ import annotations

import os

import numpy as np

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output, Param

from .rhino_io import RhinoIOError, build_3dm, file3dm_bytes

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
    params = {
        "filename": Param("str", default="structure.3dm", doc="file name, a bare name ending with .3dm"),
        "pipes": Param("bool", default=False, doc="also write each member as a closed tube mesh (layer Member pipes)"),
        "pipe_segments": Param("int", default=12, min=3, max=64, unit="1", doc="sides of a pipe mesh"),
        "default_radius": Param("float", default=0.03, min=1e-6, unit="m", doc="pipe radius when no sizing is given"),
        "deformed_scale": Param("float", default=1.0, min=0.0, unit="1",
                                doc="magnification of the FEM displacements on layer Deformed shape"),
        "buckling_scale": Param("float", default=1.0, min=0.0, unit="m",
                                doc="largest vertex move of the drawn buckling mode"),
        "graph_name": Param("str", default=None, doc="provenance: graph name ('unknown' if absent)"),
        "graph_hash": Param("str", default=None, doc="provenance: graph hash ('unknown' if absent; "
                                                     "nodegraph run --3dm writes the run's)"),
    }

    def run(self, ctx, structure, sizing, fem, field, boundary, filename, pipes, pipe_segments, default_radius,
            deformed_scale, buckling_scale, graph_name, graph_hash):
        import nodegraph

        if os.path.basename(filename) != filename or not filename.lower().endswith(".3dm"):
            raise NodeError(f"filename must be a bare name ending with .3dm, got {filename!r}", param="filename")
        prov = {"graph_name": graph_name or "unknown", "graph_hash": graph_hash or "unknown",
                "nodegraph_version": nodegraph.__version__, "node_versions": _node_versions()}
        try:
            model = build_3dm(structure, sizing, fem, field, boundary, pipes=pipes, pipe_segments=pipe_segments,
                              default_radius=default_radius, deformed_scale=deformed_scale,
                              buckling_scale=buckling_scale, provenance=prov)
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
