"""The FormStressOptimize node: 2D (plane) mode here, shell mode from :mod:`nodes.formstress.shell`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output
from nodegraph.options import option
from nodes.solver import BACKENDS

from .plane import (
    PLANE_FORMULATIONS,
    build_plane_problem,
    plane_stress_field,
    solve_plane_gp,
)
from .shell import ShellInputError, ShellOptions, optimize_shell

__all__ = ["FormStressOptimize", "FormStressOptions", "PlaneOptions", "optimize_plane"]


@dataclass(frozen=True)
class PlaneOptions:
    """FormStressOptimize's mode and its plane-mode parameters (section 2.3)."""

    mode: str = option("auto", choices=("auto", "plane", "shell"),
                       doc="plane: 2D truss from boundary forces (needs the AiryStrip); shell: section 4.1; auto: "
                           "plane if the Boundary has forces, else shell")
    solver: str = option("guided_projection", choices=("guided_projection", "convex"),
                         doc="(plane mode) guided_projection: IRLS of Equ. (15)/(16) with s = 0 on the guided "
                             "projection solver; convex: the exact optimum of the same discretization (SOCP, "
                             "Clarabel)")
    discretization: str = option("local_fit", choices=("local_fit", "p2"),
                                 doc="(plane mode) local_fit: nodal phi, Hessian per vertex from local polynomial "
                                     "fits (section 4.1; both solvers); p2: continuous piecewise-quadratic phi with "
                                     "exact face Hessians and edge creases, an upper bound of the continuum optimum "
                                     "(solver convex only; per-vertex Hessian = area-weighted average of the face "
                                     "Hessians)")
    plane_iterations: int = option(20, unit="1", min=1, max=10000,
                                   doc="(plane mode) guided projection rounds (the paper's Fig. 14 uses 10)")
    plane_formulation: str = option("nuclear", choices=PLANE_FORMULATIONS,
                                    doc="(plane mode) nuclear: eigenvalues eliminated, energy tr(H W H) (default, "
                                        "faster); eigen: the paper's variables lambda_1, lambda_2 with constraints "
                                        "C5")
    plane_irls_eps: float = option(0.01, unit="1", min=1e-16,
                                   doc="(plane mode) epsilon of Equ. (15) in units of (max|f| / span)^2, at the "
                                       "first IRLS iteration")
    plane_irls_eps_decay: float = option(0.5, unit="1", min=0.0, max=1.0,
                                         doc="(plane mode) factor applied to epsilon every round (down to 1e-8)")
    plane_fit_degree: int = option(3, unit="1", min=2, max=3,
                                   doc="(plane mode) degree of the local polynomial fits giving the Hessian "
                                       "(section 4.1)")
    plane_fit_rings: int = option(2, unit="1", min=1, max=4,
                                  doc="(plane mode) k-ring of the local fits (enlarged where under-determined)")
    boundary_members: bool = option(True,
                                    doc="(plane mode) allow a normal-derivative jump of phi along boundary edges: a "
                                        "boundary member, counted as |jump| x length in the target; false: the "
                                        "jumps are a constraint family held at 0 (guided_projection only; what "
                                        "remains is still counted in the target)")
    linear_solver: str = option("auto", choices=BACKENDS,
                                doc="(plane mode) SPD backend of the guided projection steps: 'auto' = 'banded' "
                                    "(LAPACK banded Cholesky in RCM order, the sparse default where the band is too "
                                    "wide), 'cholmod', 'splu' (docs/solver.md)")


@dataclass(frozen=True)
class FormStressOptions(ShellOptions, PlaneOptions):
    """All of FormStressOptimize's parameters: :class:`PlaneOptions` (mode, plane mode) then
    :class:`ShellOptions` (shell mode); each mode's function reads its own fields."""


def optimize_plane(mesh: dict, boundary: dict, strip: dict, opts: PlaneOptions = PlaneOptions(), *, progress=None):
    """2D mode: (StressField record, metrics, history), settings from the plane fields of ``opts``
    (:class:`PlaneOptions`). See :mod:`nodes.formstress.plane` (local_fit) and :mod:`nodes.formstress.p2` (p2)."""
    solver, discretization, boundary_members = opts.solver, opts.discretization, opts.boundary_members
    if discretization == "p2":
        if solver != "convex":
            raise ValueError("discretization 'p2' is solved by the convex solver only (set solver to 'convex')")
        if not boundary_members:
            raise ValueError("discretization 'p2' always counts the boundary members (boundary_members must be true)")
        return _optimize_plane_p2(mesh, strip)
    if solver == "convex" and not boundary_members:
        raise ValueError("boundary_members false is solved by guided_projection only: held exactly, the fitted "
                         "normal derivatives at every boundary incidence over-constrain phi (set solver to "
                         "'guided_projection' or boundary_members to true)")
    pb = build_plane_problem(mesh["V"], mesh["F"], mesh["boundary_vertex"], mesh["vertex_edge"], strip,
                             fit_degree=opts.plane_fit_degree, rings=opts.plane_fit_rings,
                             boundary_jumps=boundary_members)
    scale = pb.Fs * pb.L
    metrics = {"n_vertices": int(pb.n), "n_unknowns": len(pb.interior), "solver": solver, "discretization": "local_fit"}
    if solver == "convex":
        from .convex import solve_plane_convex

        u, info = solve_plane_convex(pb)
        history = {"target": [info["target"] * scale]}
        metrics.update({"status": info["status"], "time_s": info["time_s"], "iterations": info["iterations"]})
    else:
        u, res, info = solve_plane_gp(pb, iterations=opts.plane_iterations, formulation=opts.plane_formulation,
                                      irls_eps=opts.plane_irls_eps, irls_eps_decay=opts.plane_irls_eps_decay,
                                      backend=opts.linear_solver, progress=progress)
        history = {k: [float(x) for x in v] for k, v in res.history.items()}
        history["target_N_m"] = [float(t) * scale for t in info["targets"]]
        metrics.update({"iterations": res.iterations, "time_s": res.time_s, "backend": res.backend,
                        "formulation": opts.plane_formulation, "rms": res.rms})
    field = plane_stress_field(mesh, pb, u)
    inner = ~np.asarray(mesh["boundary_vertex"], bool)
    metrics.update({"target_N_m": field["target"], "area_term_N_m": field["area_term"],
                    "boundary_term_N_m": field["boundary_term"],
                    "max_abs_sigma_N_per_m": float(np.abs(np.r_[field["sigma1"][inner],
                                                                field["sigma2"][inner]]).max()),
                    "tension_fraction": float(np.sum(pb.area * np.maximum(field["sigma1"], 0) + pb.area *
                                                     np.maximum(field["sigma2"], 0)) /
                                              max(np.sum(pb.area * (np.abs(field["sigma1"]) + np.abs(field["sigma2"]))),
                                                  1e-300))})
    return field, metrics, history


def _optimize_plane_p2(mesh: dict, strip: dict):
    """StressField from the P2 optimum: φ at the vertices, per-vertex Hessian = area-weighted average of the
    face Hessians of the vertex star (principal stresses and directions from it); the face fields and the
    edge jumps are extra record fields (face_hessian, face_sigma1, face_sigma2, p2_nodes, p2_phi, edge_jump)."""
    from ..airy import J as JROT
    from .p2 import p2_face_hessian_at_vertices, solve_plane_p2
    from .plane import principal

    r = solve_plane_p2(mesh["V"], mesh["F"], mesh["boundary_vertex"], mesh["vertex_edge"], strip)
    pb = r["problem"]
    V = np.asarray(mesh["V"], dtype=np.float64)
    n = len(V)
    Hv = p2_face_hessian_at_vertices(pb.F, pb.area, r["hessian"], n)
    l1, l2, e1, e2 = principal(Hv[:, 0, 0], Hv[:, 0, 1], Hv[:, 1, 1])
    d1, d2 = e1 @ JROT.T, e2 @ JROT.T
    field = {
        "V": np.c_[V[:, :2], np.zeros(n)], "F": np.asarray(mesh["F"], dtype=np.int64), "phi": r["phi_vertex"],
        "hessian_phi": Hv, "sigma1": l1, "sigma2": l2, "dir1": np.c_[d1, np.zeros(n)], "dir2": np.c_[d2, np.zeros(n)],
        "boundary_vertex": np.asarray(mesh["boundary_vertex"], dtype=bool),
        "vertex_support": np.asarray(mesh["vertex_support"], dtype=np.int8),
        "target": r["target_n_m"], "member_mass_kg": 0.0,
        "area_term": r["area_term"], "boundary_term": r["boundary_term"], "interior_jump_term": r["interior_jump_term"],
        "face_hessian": r["hessian"], "face_sigma1": r["sigma1"], "face_sigma2": r["sigma2"],
        "p2_nodes": r["nodes"], "p2_phi": r["phi"], "edge_jump": r["jump"], "edges": pb.edges,
    }
    A = np.abs(pb.area) * pb.L ** 2
    jl = pb.jw * pb.L
    jv = r["jump"].ravel()
    tens = A @ (np.maximum(r["sigma1"], 0) + np.maximum(r["sigma2"], 0)) + jl @ np.maximum(jv, 0)
    inner = ~field["boundary_vertex"]
    metrics = {"n_vertices": int(n), "n_unknowns": r["n_free"], "n_p2_nodes": r["n_nodes"], "solver": "convex",
               "discretization": "p2", "status": r["status"], "time_s": r["time_s"], "iterations": r["iterations"],
               "target_N_m": r["target_n_m"], "area_term_N_m": r["area_term"], "boundary_term_N_m": r["boundary_term"],
               "interior_jump_term_N_m": r["interior_jump_term"],
               "max_abs_sigma_N_per_m": float(np.max(np.abs(np.r_[l1[inner], l2[inner]]))) if inner.any() else 0.0,
               "tension_fraction": float(tens / max(r["target_n_m"], 1e-300))}
    return field, metrics, {"target": [r["target_n_m"]]}


class FormStressOptimize(Node):
    type_id = "FormStressOptimize"
    version = 12
    allow_nonfinite = ("history",)  # nan where a residual family is not evaluated (C7 without alignment)
    doc = """Optimal Airy stress potential phi (and, in shell mode, design surface s) on the triangulated
    planform. Plane mode (2D trusses, paper sections 2.3 and 4.2): phi minimizing the total absolute
    curvature  integral |sigma_1| + |sigma_2| dA + boundary members (Prop. 4, Equ. (5), (6)), with
    boundary values from the AiryStrip. Shell mode: section 4.1 (see nodes/formstress/shell.py)."""
    inputs = {
        "mesh": Input("TriMesh", "triangulated planform (BoundaryInput.mesh)"),
        "boundary": Input("Boundary", "boundary with supports and (plane mode) forces"),
        "strip": Input("AiryStrip", "boundary Airy potential from the loads; required in plane mode", required=False),
    }
    outputs = {
        "field": Output("StressField",
                        "phi, Hessian, principal stresses sigma1 >= sigma2 (N/m) and directions, target"),
        "history": Output("json", "{family: [RMS residual per iteration]} (Fig. 13), plus the target per round"),
    }
    options = FormStressOptions

    def run(self, ctx, mesh, boundary, strip=None, opts=None):
        mode = opts.mode
        if mode == "auto":
            mode = "plane" if boundary.get("has_forces", False) else "shell"
        if mode == "plane":
            if strip is None:
                raise NodeError("plane mode needs the 'strip' input (connect AiryStrip.strip)", input="strip")
            if not boundary.get("has_forces", False):
                raise NodeError("plane mode needs boundary forces (BoundaryInput 'forces')", input="boundary")

            def progress(k, info):
                ctx.progress(f"iteration {k}", step=info.get("step"))
                ctx.check_cancelled()

            try:
                field, metrics, history = optimize_plane(mesh, boundary, strip, opts, progress=progress)
            except (ValueError, RuntimeError, FloatingPointError) as e:
                raise NodeError(f"plane optimization failed: {e}") from None
            metrics["mode"] = "plane"
            return {"field": field, "history": history}, metrics

        def sprogress(k, info):
            ctx.progress(f"iteration {k}", alpha=info.get("alpha"))
            ctx.check_cancelled()

        try:
            field, metrics, history = optimize_shell(mesh, boundary, opts, progress=sprogress)
        except ShellInputError as e:
            raise NodeError(str(e), param=e.param, input=e.input) from None
        except (ValueError, RuntimeError, FloatingPointError, np.linalg.LinAlgError) as e:
            raise NodeError(f"shell optimization failed: {e}") from None
        metrics = dict(metrics)
        metrics["mode"] = "shell"
        load = metrics.get("total_load_n")
        if load is None or not np.isfinite(load) or load <= 0:
            raise NodeError(f"shell optimization gave a total load of {load} N (zero, negative or not finite): check "
                            "panel_load_n_per_m2, area_load_n_per_m2 and min_member_weight_n_per_m",
                            param="area_load_n_per_m2")
        if not metrics["converged"]:
            over = ", ".join(f"{k} {v:.2e}" for k, v in sorted(metrics["above_tol"].items(), key=lambda kv: -kv[1]))
            change = metrics.get("target_last_change_rel")
            change = "n/a" if change is None else f"{change:.2e}"
            ctx.warn(f"shell optimization not converged after {metrics['iterations']} iterations (max_iterations "
                     f"{metrics['max_iterations']}): constraint RMS above tol ({metrics['tol']:g}; C6, C7 "
                     f"{metrics['alignment_tol']:g}): {over or 'none'}; target "
                     f"{metrics['target_n_m']:.4g} N*m changed by {change} (relative, "
                     f"target_rtol {metrics['target_rtol']:g}) in the last step. Raise max_iterations or see "
                     "docs/shell.md 'Stopping rule'")
        return {"field": field, "history": history}, metrics
