"""The Planarize node: thin wrapper over :func:`nodes.planarize.core.planarize`."""
from __future__ import annotations

import numpy as np

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output, Param
from nodes.solver import BACKENDS

from .. import planarize_check as chk
from .core import DEFAULT_WEIGHTS, PlanarizeError, planarize, target_shortfalls
from .topology import fan_triangulate, poly_topology
from .weld import weld_collapsed_members

__all__ = ["Planarize"]


class Planarize(Node):
    type_id = "Planarize"
    version = 12
    doc = """
    Planar quad panels in equilibrium: the post-processing of Kilian et al. 2017, section 3.3 step 3
    (Fig. 6d), "exactly the problem solved by Tang et al. [2014]", with the guided projection solver.

    Shells: every face with >= 4 vertices becomes planar; every vertex that is not supported
    (vertex_support 0 or interior) is in equilibrium under the vertical dead load (panel and area
    loads by face area, member weight by length, lumped to the vertices) with the member forces
    N = q * length (tension positive); supported vertices (free_z, fixed) carry the reactions;
    boundary vertices glide along the boundary polygon in x, y (fixed supports also follow its
    heights); the mesh is guided towards the design surface (the StressField's triangle mesh,
    tangent-plane closeness, re-linearized) and polyline fairness. 2D trusses (mode truss2d, or auto
    when the Boundary has forces): z = 0, loads are the boundary forces at the polygon corners, every
    vertex is balanced in x, y, no planarity. After the iteration the force densities are solved
    exactly (sparse least squares) at the final geometry and the equilibrium residual is verified by
    separate code (nodes/planarize_check.py). The deviation from the design surface is reported as the
    symmetric Hausdorff distance (hausdorff_m, and hausdorff_rel_span over the Boundary's span; to the
    input mesh when no field is connected). All faces stay as they come (quads) unless
    split_boundary_cells / split_singular_faces triangulate some. A result that is not accepted
    (planarity, equilibrium, constraint RMS or collapsed members) warns, naming what was missed.
    """
    inputs = {
        "mesh": Input("PolyMesh", doc="quad-dominant mesh from QuadExtract (nearly planar, nearly in equilibrium)"),
        "boundary": Input("Boundary", doc="boundary polygon (gliding), heights, support kinds, 2D forces"),
        "field": Input("StressField", required=False,
                       doc="design surface (V, F) for closeness; without it, closeness is to the input mesh"),
    }
    outputs = {"structure": Output("Structure", doc="planarized mesh with member forces, loads and residuals")}
    params = {
        "mode": Param("str", default="auto", choices=("auto", "shell", "truss2d"),
                      doc="shell (vertical loads, planar panels) or truss2d (planar truss, boundary forces); "
                          "auto: truss2d when the Boundary has forces"),
        "panel_load_n_per_m2": Param("float", default=500.0, unit="N/m^2", min=0.0,
                                     doc="panel self-weight per surface area (default 500 N/m^2: about 20 mm "
                                         "glass, 2500 kg/m^3 * 0.02 m * 9.81 m/s^2)"),
        "area_load_n_per_m2": Param("float", default=0.0, unit="N/m^2", min=0.0,
                                    doc="further area loads (maintenance, snow) per surface area"),
        "member_weight_n_per_m": Param("float", default=165.0, unit="N/m", min=0.0,
                                       doc="member self-weight per length (default 165 N/m: a nominal CHS "
                                           "114.3x6.3 steel tube, 16.8 kg/m)"),
        "compression_only": Param("bool", default=False, doc="all members in compression (q = -lam^2)"),
        "tension_only": Param("bool", default=False, doc="all members in tension (q = lam^2)"),
        "fixed_vertices": Param("array", default=[], doc="indices of vertices that keep their input position"),
        "iterations": Param("int", default=0, min=0, max=1000,
                            doc="guided iterations (constraints + closeness/fairness energies) before the "
                                "projection; stop early when no constraint improves by 5 %; off by default (with "
                                "projection = nearest they did not reduce the movement)"),
        "polish_iterations": Param("int", default=30, min=0, max=1000,
                                   doc="projection iterations (energies times polish_factor) until every "
                                       "constraint family's RMS residual is below tol"),
        "polish_factor": Param("float", default=0.0, unit="1", min=0.0, max=1.0,
                               doc="energy weights in the projection phase, relative to the guided phase"),
        "tol": Param("float", default=1e-6, unit="1", min=0.0,
                     doc="RMS residual of every (scaled) constraint family at which the projection stops"),
        "weights": Param("json", default={},
                         doc="override family weights (dimensionless, families scaled to O(1)): "
                             + ", ".join(f"{k}={v:g}" for k, v in DEFAULT_WEIGHTS.items())),
        "load_model": Param("str", default="direct", choices=("auxiliary", "direct"),
                            doc="auxiliary: edge lengths and face areas are variables (all constraints "
                                "quadratic, as in Tang et al.); direct: loads computed from the vertices with "
                                "their exact Jacobian (fewer variables, faster)"),
        "projection": Param("str", default="nearest", choices=("nearest", "gp"),
                            doc="projection onto the constraints after the guided phase: nearest = "
                                "least-distance Gauss-Newton projection to the INPUT vertices (force densities "
                                "and normals cheap), then the GP polish; gp = GP polish only (damping relative to "
                                "the last iterate; drifts along the constraint manifold, ~40 % more movement)"),
        "nearest_iterations": Param("int", default=8, min=0, max=1000,
                                    doc="steps of the least-distance projection (projection = nearest)"),
        "aux_metric": Param("float", default=1e-2, unit="1", min=0.0,
                            doc="weight of the normals and force densities (scaled units) relative to the "
                                "vertices (weight 1, in units of the mean edge length) in the projection's distance; "
                                "0 (a distance on the vertices only) needs nearest_proximal > 0"),
        "nearest_proximal": Param("float", default=0.0, unit="1", min=0.0, max=1.0,
                                  doc="off by default (0): proximal damping (scaled units) of every least-distance "
                                      "step, solved by nearest_refinements proximal-point refinements from the current "
                                      "iterate; keeps the step well-conditioned for small aux_metric"),
        "nearest_refinements": Param("int", default=20, min=1, max=1000,
                                     doc="proximal refinement solves per least-distance step (nearest_proximal > 0)"),
        "support_metric": Param("float", default=1.0, unit="1", min=1e-12,
                                doc="weight of the supported vertices in the projection's distance (> 1 keeps "
                                    "them closer to their input positions)"),
        "split_boundary_cells": Param("str", default="none", choices=("none", "non_quads", "supported"),
                                      doc="design decision, off by default: fan-triangulate boundary cells before "
                                          "planarizing (each split adds k - 3 members; the panel becomes k - 2 "
                                          "triangles): non_quads = cells with >= 5 vertices touching a support; "
                                          "supported = every cell with >= 4 vertices touching a support (the first "
                                          "row, which cannot be planar where the surface twists at a straight support)"),
        "split_singular_faces": Param("bool", default=False,
                                      doc="design decision, off by default: also fan-triangulate the faces around the "
                                          "mesh's singular vertices (PolyMesh 'singular'; each quad adds one member), "
                                          "where the cross turns too fast for planar quads in equilibrium"),
        "boundary_spacing": Param("float", default=0.0, unit="1", min=0.0, max=1.0,
                                  doc="off by default (0): every gliding boundary member keeps its orientation and at "
                                      "least this fraction of its input length along the boundary (without it two "
                                      "gliding vertices may slide onto each other: a collapsed member, reported as "
                                      "n_collapsed_members)"),
        "robust": Param("bool", default=True,
                        doc="when the result misses the targets (planarity max 0.5 %, mean 0.1 %, residual 1e-6 of "
                            "the total load, or a constraint RMS >= tol), retry from other starts (guided path; "
                            "faces fixed by three supports started in their plane; line search) and keep the "
                            "first accepted result, else the best; info 'attempts' lists the tries"),
        "weld_collapsed": Param("bool", default=True,
                                doc="merge the two vertices of every member the planarization shrank to numerically "
                                    "zero length (< 1e-4 of the mean edge length; two gliding boundary vertices slid "
                                    "onto each other): the member is removed, duplicates merged, equilibrium and "
                                    "planarity re-verified (metric n_welded_members)"),
        "backend": Param("str", default="auto", choices=BACKENDS,
                         doc="Cholesky backend of the solver: 'auto' (cholmod, else splu), 'cholmod', 'splu', "
                             "'banded' (docs/solver.md)"),
    }

    def run(self, ctx, mesh, boundary, field, mode, panel_load_n_per_m2, area_load_n_per_m2, member_weight_n_per_m,
            compression_only, tension_only, fixed_vertices, iterations, polish_iterations, polish_factor, tol,
            weights, load_model, projection, nearest_iterations, aux_metric, nearest_proximal, nearest_refinements,
            support_metric, split_boundary_cells, split_singular_faces, boundary_spacing, robust, weld_collapsed,
            backend):
        dV = dF = None
        if field is not None:
            dV, dF = field["V"], field["F"]
        has_forces = bool(boundary.get("has_forces", False))
        try:
            fixed = [int(v) for v in fixed_vertices]
        except (TypeError, ValueError):
            raise NodeError("fixed_vertices must be a list of vertex indices", param="fixed_vertices") from None
        try:
            out = planarize(
                mesh["V"], mesh["face_vertices"], mesh["face_offsets"], boundary_vertex=mesh.get("boundary_vertex"),
                vertex_support=mesh.get("vertex_support"), polygon=boundary["polygon"], polygon_z=boundary.get("z"),
                polygon_forces=boundary["forces"] if has_forces else None, polygon_corner=mesh.get("polygon_corner"),
                design_V=dV, design_F=dF, mode=mode, panel_load=panel_load_n_per_m2, area_load=area_load_n_per_m2,
                member_weight=member_weight_n_per_m, compression_only=compression_only, tension_only=tension_only,
                fixed_vertices=fixed, iterations=iterations,
                polish_iterations=polish_iterations, polish_factor=polish_factor, weights=dict(weights or {}),
                tol=tol, load_model=load_model, backend=backend, projection=projection,
                nearest_iterations=nearest_iterations, aux_metric=aux_metric, support_metric=support_metric, robust=robust,
                split_boundary_cells=split_boundary_cells, boundary_spacing=boundary_spacing,
                split_singular_faces=split_singular_faces, singular=mesh.get("singular"),
                nearest_proximal=nearest_proximal, nearest_refinements=nearest_refinements,
                progress=lambda msg, **kw: ctx.progress(msg, **kw))
        except PlanarizeError as e:
            field_name = e.field or "mesh"
            if field_name in self.inputs:
                raise NodeError(str(e), input=field_name) from None
            raise NodeError(str(e), param=field_name if field_name in self.params else None) from None
        n_in = len(out["V"])
        n_collapsed_kept = int(out["info"]["n_collapsed_members"])
        if weld_collapsed:
            out = weld_collapsed_members(out)
        info = out["info"]
        V = out["V"]
        vmap = out.get("vertex_map", np.arange(n_in))
        vs_in = mesh.get("vertex_support")
        vs_in = np.full(n_in, -1, np.int8) if vs_in is None else np.asarray(vs_in, dtype=np.int8)
        vs = np.full(len(V), -1, np.int8)
        np.maximum.at(vs, vmap, vs_in)
        bv = np.zeros(len(V), bool)
        np.logical_or.at(bv, vmap, np.asarray(mesh.get("boundary_vertex", np.zeros(n_in, bool)), dtype=bool))
        area_load = float(panel_load_n_per_m2 + area_load_n_per_m2) if info["mode"] == "shell" else 0.0
        structure = {
            "V": V, "edges": out["edges"], "face_vertices": out["face_vertices"], "face_offsets": out["face_offsets"],
            "supported": out["supported"], "vertex_support": vs, "axial_force": out["axial_force"],
            "force_density": out["force_density"], "vertex_load": out["vertex_load"], "residual": out["residual"],
            "planarity": out["planarity"], "area_load_n_per_m2": area_load,
            # the permanent part of area_load_n_per_m2 (panels: G in nodes/loads.py; the rest is variable, Q)
            "panel_load_n_per_m2": float(panel_load_n_per_m2) if info["mode"] == "shell" else 0.0,
            # extra fields
            "reaction": out["reaction"], "member_weight_n_per_m": float(member_weight_n_per_m) if
            info["mode"] == "shell" else 0.0, "mode": info["mode"],
            "boundary_vertex": bv,
        }
        metrics = {k: v for k, v in info.items()}
        # Maxwell's load-path theorem: sum |f| l = 2 x tension + loads x height + thrust (planarize_check.load_path)
        lp = chk.load_path(V, out["edges"], out["axial_force"], out["vertex_load"], out["supported"])
        metrics.update({"load_path_tension_n_m": lp["tension_fl_n_m"],
                        "load_path_compression_n_m": lp["compression_fl_n_m"],
                        "load_path_loads_n_m": lp["load_term_n_m"], "load_path_thrust_n_m": lp["reaction_term_n_m"]})
        span = float(boundary.get("span", np.ptp(V[:, :2], axis=0).max()))
        if info["mode"] == "shell":
            top = poly_topology(out["face_vertices"], out["face_offsets"], len(V))
            T = fan_triangulate(top)
            if field is not None:
                h = chk.hausdorff_distance(V, T, field["V"], field["F"])
            else:  # the input mesh with its own faces and numbering (welding renumbers the output's vertices)
                T_in = fan_triangulate(poly_topology(mesh["face_vertices"], mesh["face_offsets"], len(mesh["V"])))
                h = chk.hausdorff_distance(V, T, np.asarray(mesh["V"], dtype=np.float64), T_in)
            metrics["hausdorff_m"] = h
            metrics["hausdorff_rel_span"] = h / span if span > 0 else 0.0
        # the delivered structure (after welding collapsed members, re-verified by weld_collapsed_members)
        # is accepted when it meets every target; welded members are reported, not warned about
        info["accepted_before_weld"] = metrics["accepted_before_weld"] = bool(info["accepted"])
        if weld_collapsed and info.get("n_welded_members") and info["meets_targets"]:
            info["accepted"] = not target_shortfalls(info, float(tol))
            metrics["accepted"] = info["accepted"]
        if not (info["accepted"] and info["meets_targets"]):
            self._warn_not_accepted(ctx, info, float(tol), n_collapsed_kept)
        return {"structure": structure}, metrics

    @staticmethod
    def _warn_not_accepted(ctx, info: dict, tol: float, n_collapsed_kept: int) -> None:
        """One warning naming every missed target with its value and limit (after welding), the collapsed
        members of the kept attempt and the attempts tried."""
        missed = target_shortfalls(info, tol)
        if n_collapsed_kept and not info.get("n_collapsed_members"):
            missed.append(f"{n_collapsed_kept} collapsed member(s) in the kept attempt "
                          f"({info.get('n_welded_members', 0)} welded)")
        tried = len(info.get("attempts", [])) or 1
        if not missed:
            kept = (info.get("attempts") or [{}])[int(info.get("attempt_used", 1)) - 1]
            missed.append(f"the kept attempt scored {kept.get('score', float('nan')):.3g} (largest value / limit "
                          "before welding)")
        ctx.warn(f"Planarize ended with accepted={str(bool(info['accepted'])).lower()}, "
                 f"meets_targets={str(bool(info['meets_targets'])).lower()}: " + "; ".join(missed)
                 + f" (attempt {info.get('attempt_used', 1)} of {tried} kept)")
