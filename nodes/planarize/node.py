"""The Planarize node: thin wrapper over :func:`nodes.planarize.core.planarize`."""
from __future__ import annotations

import dataclasses

import numpy as np

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output

from .. import planarize_check as chk
from .core import PlanarizeError, PlanarizeOptions, planarize, target_shortfalls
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
    options = PlanarizeOptions

    def run(self, ctx, mesh, boundary, field, opts):
        dV = dF = None
        if field is not None:
            dV, dF = field["V"], field["F"]
        has_forces = bool(boundary.get("has_forces", False))
        try:
            fixed = [int(v) for v in opts.fixed_vertices]
        except (TypeError, ValueError):
            raise NodeError("fixed_vertices must be a list of vertex indices", param="fixed_vertices") from None
        try:
            out = planarize(
                mesh["V"], mesh["face_vertices"], mesh["face_offsets"], boundary_vertex=mesh.get("boundary_vertex"),
                vertex_support=mesh.get("vertex_support"), polygon=boundary["polygon"], polygon_z=boundary.get("z"),
                polygon_forces=boundary["forces"] if has_forces else None, polygon_corner=mesh.get("polygon_corner"),
                design_V=dV, design_F=dF, singular=mesh.get("singular"),
                opts=dataclasses.replace(opts, fixed_vertices=fixed, weights=dict(opts.weights or {})),
                progress=lambda msg, **kw: ctx.progress(msg, **kw))
        except PlanarizeError as e:
            field_name = e.field or "mesh"
            if field_name in self.inputs:
                raise NodeError(str(e), input=field_name) from None
            raise NodeError(str(e), param=field_name if field_name in self.params else None) from None
        n_in = len(out["V"])
        n_collapsed_kept = int(out["info"]["n_collapsed_members"])
        if opts.weld_collapsed:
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
        area_load = float(opts.panel_load_n_per_m2 + opts.area_load_n_per_m2) if info["mode"] == "shell" else 0.0
        structure = {
            "V": V, "edges": out["edges"], "face_vertices": out["face_vertices"], "face_offsets": out["face_offsets"],
            "supported": out["supported"], "vertex_support": vs, "axial_force": out["axial_force"],
            "force_density": out["force_density"], "vertex_load": out["vertex_load"], "residual": out["residual"],
            "planarity": out["planarity"], "area_load_n_per_m2": area_load,
            # the permanent part of area_load_n_per_m2 (panels: G in nodes/loads.py; the rest is variable, Q)
            "panel_load_n_per_m2": float(opts.panel_load_n_per_m2) if info["mode"] == "shell" else 0.0,
            # extra fields
            "reaction": out["reaction"], "member_weight_n_per_m": float(opts.member_weight_n_per_m) if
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
        if opts.weld_collapsed and info.get("n_welded_members") and info["meets_targets"]:
            info["accepted"] = not target_shortfalls(info, float(opts.tol))
            metrics["accepted"] = info["accepted"]
        if not (info["accepted"] and info["meets_targets"]):
            self._warn_not_accepted(ctx, info, float(opts.tol), n_collapsed_kept)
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
