"""QuadExtract pipeline: CrossField record + Boundary record -> PolyMesh record and quality metrics
(paper section 3.3 step 2; section 2.3 step 3). See :mod:`nodes.quad.miq` and :mod:`nodes.quad.extract`."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from nodegraph.options import option

from . import metrics as M
from .extract import extract_quad_mesh
from .miq import seamless_parametrization

__all__ = ["QuadExtractOptions", "quad_extract"]


@dataclass(frozen=True)
class QuadExtractOptions:
    """Settings of :func:`quad_extract` (the QuadExtract node's parameters)."""

    edge_length: float = option(unit="m", min=0.0, doc="target edge length of the quads")
    alignment_weight: float = option(10.0, min=0.0, max=1e4, unit="1",
                                     doc="alpha: extra weight of the cross terms (grad u . d2)^2 + (grad v . d1)^2; "
                                         "frees the scale along each family, improves alignment")
    stiffening_passes: int = option(10, min=0, max=50, unit="1",
                                    doc="maximum number of stiffening re-solves while uv triangles are flipped")
    min_cell_area: float = option(0.25, min=0.0, max=1.0, unit="1",
                                  doc="boundary cells smaller than this times edge_length^2 are collapsed onto the "
                                      "boundary (or merged when thinner than 0.15 edge_length / smaller than 0.05 "
                                      "edge_length^2)")
    snap_distance: float = option(0.4, min=0.0, max=1.0, unit="1",
                                  doc="how far (times edge_length) a corner may be moved onto the boundary when "
                                      "collapsing")
    align_boundary: bool = option(False, unit="1",
                                  doc="make boundary edges that follow the cross integer isolines (with CrossField "
                                      "align_boundary: whole boundary cells become quads)")
    boundary_align_deg: float = option(20.0, min=0.0, max=45.0, unit="deg",
                                       doc="with align_boundary: a boundary edge within this angle of an arm of the "
                                           "cross is constrained")


def quad_extract(cross: dict, boundary: dict, opts: QuadExtractOptions):
    """Field-aligned quad mesh of the domain of ``boundary`` following ``cross`` (settings:
    :class:`QuadExtractOptions`).

    Returns (PolyMesh record, metrics dict)."""
    edge_length, alignment_weight, stiffening_passes = opts.edge_length, opts.alignment_weight, opts.stiffening_passes
    min_cell_area, snap_distance = opts.min_cell_area, opts.snap_distance
    boundary_align_deg = opts.boundary_align_deg if opts.align_boundary else None
    ell = float(edge_length)
    if not ell > 0:
        raise ValueError("edge_length must be positive")
    V, F = cross["V"], cross["F"]
    d1 = cross["d1"]
    d2 = cross.get("d2")
    if d2 is None:
        import igl
        _, _, N = igl.local_basis(np.ascontiguousarray(V, float), np.ascontiguousarray(F, np.int64))
        d2 = np.cross(N, d1)
    span = float(np.linalg.norm(V[:, :2].max(0) - V[:, :2].min(0)))
    if span / ell > 2000:
        raise ValueError(f"edge_length {ell:g} m is too small for a domain of {span:g} m")
    t0 = time.perf_counter()
    par = seamless_parametrization(V, F, d1, d2, ell, cross["singular_vertices"], alignment_weight,
                                   stiffening_passes, boundary_align_deg=boundary_align_deg)
    t1 = time.perf_counter()
    mesh = extract_quad_mesh(V, F, par["Fc"], par["I"], par["uv"], boundary["polygon"], ell,
                             boundary.get("support"), min_cell_area=min_cell_area, snap_distance=snap_distance)
    t2 = time.perf_counter()
    Vq, fv, fo = mesh["V"], mesh["face_vertices"], mesh["face_offsets"]
    sizes = np.diff(fo)
    mesh["planarity"] = M.planarity(Vq, fv, fo)
    mesh["is_quad"] = sizes == 4
    mesh["n_sides"] = sizes.astype(np.int64)
    mesh["interior_face"] = M.interior_faces(fv, fo, mesh["boundary_vertex"])
    mesh["flipped"] = M.flipped_faces(Vq, fv, fo)
    mesh["corner_angle_deg"] = M.corner_angles(Vq, fv, fo)
    mesh["valence"] = M.valence(len(Vq), fv, fo).astype(np.int64)
    # field singularities -> nearest interior vertex
    sing = np.zeros(len(Vq), bool)
    sidx = np.zeros(len(Vq), np.int64)
    sp = cross.get("singular_positions")
    if sp is None:
        sp = V[cross["singular_vertices"]]
    inner = np.nonzero(~mesh["boundary_vertex"])[0]
    if len(sp) and len(inner):
        d, j = cKDTree(Vq[inner, :2]).query(np.asarray(sp)[:, :2])
        ok = d < ell
        sing[inner[j[ok]]] = True
        sidx[inner[j[ok]]] = np.asarray(cross["singular_index"])[ok]
    mesh["singular"] = sing
    mesh["singular_index"] = sidx
    mesh["edge_length"] = ell
    mesh["vertex_support"] = mesh["vertex_support"].astype(np.int8)
    q = M.summary(mesh, ell, cross, sp)
    t3 = time.perf_counter()
    metrics = dict(q)
    metrics.update({
        "flips_uv": int(par["flips"]), "flips_per_pass": [int(x) for x in par["flips_per_pass"]],
        "seam_residual": par["seam_residual"], "n_solves": int(par["n_solves"]),
        "n_seam_edges": int(par["n_seam_edges"]),
        "n_boundary_constraints": int(par["n_boundary_rows"]), "n_singularities": len(cross["singular_vertices"]),
        "n_merged_cells": mesh["n_merged_cells"], "n_snapped_vertices": mesh["n_snapped_vertices"],
        "n_restored_corners": mesh["n_restored_corners"],
        "time_miq_s": t1 - t0, "time_extract_s": t2 - t1, "time_metrics_s": t3 - t2,
        "time_isolines_s": mesh["time_isolines_s"], "time_polygonize_s": mesh["time_polygonize_s"],
    })
    for k in ("time_isolines_s", "time_polygonize_s", "time_mesh_s", "n_segments"):
        mesh.pop(k, None)
    metrics = {k: (float(v) if isinstance(v, (np.floating,)) else v) for k, v in metrics.items()}
    return mesh, metrics
