"""Node types CrossField and QuadExtract (paper section 3.3 step 2, section 2.3 step 3)."""
from __future__ import annotations

import time

import numpy as np

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output

from .crossfield import CrossFieldOptions, cross_field
from .quadmesh import QuadExtractOptions, quad_extract

__all__ = ["CrossField", "QuadExtract", "quad_count_error"]

#: most quads QuadExtract makes (the example shells have about 2000; Planarize's time grows faster than that)
MAX_QUADS = 20_000


def quad_count_error(polygon, edge_length: float) -> str | None:
    """About area / edge_length^2 quads cover the polygon: a message with the numbers if more than
    :data:`MAX_QUADS`, else None (computed before anything is allocated)."""
    P = np.asarray(polygon, dtype=np.float64)
    Q = P - P.mean(axis=0)
    area = abs(0.5 * float(np.sum(Q[:, 0] * np.roll(Q[:, 1], -1) - np.roll(Q[:, 0], -1) * Q[:, 1])))
    with np.errstate(all="ignore"):
        n = float(np.float64(area) / np.float64(edge_length) / np.float64(edge_length))
    if not n > MAX_QUADS:
        return None
    return (f"edge_length {edge_length:.3g} m would make about {n:.3g} quads over the {area:.3g} m^2 domain "
            f"(limit {MAX_QUADS:,}): choose a larger edge length")


class CrossField(Node):
    type_id = "CrossField"
    version = 1
    doc = """Smooth 4-fold direction field per face from the principal stress directions, on the lifted
    surface (x, y, s) where the two directions are orthogonal. One complex sparse solve minimizes
    sum_edges |w_g - rho_fg w_f|^2 + smoothing * sum_f c_f |w_f - w0_f|^2 with w = exp(4 i theta)
    (docs/quad.md). Reports the singularities with their signed index in quarter turns."""
    inputs = {"field": Input("StressField", doc="principal directions dir1 per vertex on the design surface")}
    outputs = {"cross": Output("CrossField", doc="per-face cross d1 (d2 = n x d1), singularities")}
    options = CrossFieldOptions

    def run(self, ctx, field, opts):
        t = time.perf_counter()
        for k in ("V", "F", "dir1"):
            if k not in field:
                raise NodeError(f"StressField has no field {k!r}", input="field")
        try:
            rec = cross_field(field["V"], field["F"], field["dir1"], field.get("sigma1"), field.get("sigma2"),
                              field.get("boundary_vertex"), opts)
        except ValueError as e:
            raise NodeError(str(e), input="field") from None
        k = rec["singular_index"]
        metrics = {"n_singularities": len(k), "n_positive": int((k > 0).sum()), "n_negative": int((k < 0).sum()),
                   "index_sum_quarters": int(k.sum()), "w_magnitude_min": rec["w_magnitude_min"],
                   "time_s": time.perf_counter() - t}
        return {"cross": rec}, metrics


class QuadExtract(Node):
    type_id = "QuadExtract"
    version = 3
    doc = """Quad mesh whose edges follow the cross field: mixed-integer quadrangulation (Bommes et al. 2009:
    seamless parametrization, integer seam translations and singularities by greedy rounding, stiffening
    against flipped triangles), integer isolines assembled in the xy-plane and clipped by the exact boundary
    polygon, lifted onto z = s(x, y). Boundary cells are polygons; small ones are collapsed or merged."""
    inputs = {"cross": Input("CrossField", doc="cross field on the lifted surface"),
              "boundary": Input("Boundary", doc="the exact polygon to clip against, with support kinds")}
    outputs = {"mesh": Output("PolyMesh", doc="polygon mesh, mostly quads, counter-clockwise seen from +z")}
    options = QuadExtractOptions

    def run(self, ctx, cross, boundary, opts):
        edge_length = opts.edge_length
        if not edge_length > 0:
            raise NodeError("edge_length must be positive", param="edge_length")
        if "polygon" not in boundary:
            raise NodeError("Boundary has no polygon", input="boundary")
        err = quad_count_error(boundary["polygon"], edge_length)
        if err is not None:
            raise NodeError(err, param="edge_length")
        span = float(np.linalg.norm(np.ptp(np.asarray(boundary["polygon"]), axis=0)))
        if span / edge_length > 2000:
            raise NodeError(f"edge_length {edge_length:g} m is too small for a domain of {span:g} m",
                            param="edge_length")
        try:
            mesh, metrics = quad_extract(cross, boundary, opts)
        except (ValueError, RuntimeError) as e:
            raise NodeError(f"quad extraction failed: {e}") from None
        return {"mesh": mesh}, metrics
