"""TrussLP: the paper's "final round of direct optimization" of a 2D truss (section 2.3, step 4).

On a truss of FIXED topology and geometry (the quad mesh along the principal stress directions of the
optimal Airy potential, after QuadExtract and Planarize), find the member forces that balance the
boundary loads with the least volume, i.e. with the least

    Σ_e |f_e| ℓ_e                                                      (Equ. (1), Prop. 2)

subject to nodal equilibrium  Σ_{e ∋ i} f_e u_ie + p_i = 0  at every vertex, u_ie the unit vector from
vertex i along member e. With f = f⁺ - f⁻, f± ≥ 0, this is a linear program, solved with HiGHS (scipy).
By Michell's theorem (Prop. 2) the optimal volume is Σ|f|ℓ / σ when every member is fully stressed at
|σ^min| = |σ^max| = σ.

The LP is kept apart from the layout-optimization oracle (nodes/oracle/layout.py) on purpose: the oracle
checks this pipeline and must not share its code.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output, Param

__all__ = ["equilibrium_operator", "min_volume_forces", "cell_diagonals", "TrussLP"]


def cell_diagonals(face_vertices: np.ndarray, face_offsets: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """The diagonals of every face (vertex pairs of a face that are not already members), (k, 2) int64."""
    fv, fo = np.asarray(face_vertices, np.int64), np.asarray(face_offsets, np.int64)
    sizes = np.diff(fo)
    pairs = []
    for k in np.unique(sizes):  # loop over face sizes (3, 4, 5...), vectorized over the faces of each size
        if k < 4:
            continue
        idx = fo[:-1][sizes == k][:, None] + np.arange(k)
        F = fv[idx]
        i, j = np.triu_indices(k, 2)
        keep = ~((i == 0) & (j == k - 1))
        pairs.append(np.stack([F[:, i[keep]], F[:, j[keep]]], -1).reshape(-1, 2))
    if not pairs:
        return np.zeros((0, 2), np.int64)
    D = np.unique(np.sort(np.vstack(pairs), axis=1), axis=0)
    known = {tuple(e) for e in np.sort(np.asarray(edges, np.int64), axis=1).tolist()}
    return np.array([d for d in D.tolist() if tuple(d) not in known], dtype=np.int64).reshape(-1, 2)


def equilibrium_operator(V2: np.ndarray, edges: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """B (2n, m) with (B f)[2i + c] = Σ_e f_e u_ie[c], the resultant of the member forces acting on vertex i
    (tension positive pulls i towards the other end); and the member lengths ℓ (m,)."""
    V2 = np.asarray(V2, dtype=np.float64)[:, :2]
    E = np.asarray(edges, dtype=np.int64)
    d = V2[E[:, 1]] - V2[E[:, 0]]
    ell = np.linalg.norm(d, axis=1)
    if np.any(ell <= 0):
        raise ValueError(f"{int(np.sum(ell <= 0))} member(s) have zero length")
    u = d / ell[:, None]
    m = len(E)
    rows = np.r_[2 * E[:, 0], 2 * E[:, 0] + 1, 2 * E[:, 1], 2 * E[:, 1] + 1]
    cols = np.tile(np.arange(m), 4)
    vals = np.r_[u[:, 0], u[:, 1], -u[:, 0], -u[:, 1]]
    return sp.csr_matrix((vals, (rows, cols)), shape=(2 * len(V2), m)), ell


def min_volume_forces(V2: np.ndarray, edges: np.ndarray, loads: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Member forces f (m,) (N, tension positive) minimizing Σ|f|ℓ with B f + p = 0.

    Returns (f, Σ|f|ℓ in N*m, max equilibrium residual in N). Raises ValueError if no member forces
    balance the loads (a mechanism for this load)."""
    B, ell = equilibrium_operator(V2, edges)
    p = np.asarray(loads, dtype=np.float64)[:, :2].ravel()
    m = B.shape[1]
    # solve in units of the largest load and the longest member (HiGHS' tolerances are absolute)
    p_scale = max(float(np.abs(p).max(initial=0.0)), 1e-300)
    c, A = np.r_[ell, ell] / ell.max(), sp.hstack([B, -B]).tocsr()
    res = linprog(c, A_eq=A, b_eq=-p / p_scale, bounds=(0, None), method="highs")
    if res.status != 0:
        # HiGHS' presolve can call a feasible but badly conditioned problem (very short boundary members)
        # infeasible; the plain simplex decides it
        res = linprog(c, A_eq=A, b_eq=-p / p_scale, bounds=(0, None), method="highs", options={"presolve": False})
    if res.status != 0:
        raise ValueError(f"no member forces balance the loads on this truss (HiGHS: {res.message})")
    f = (res.x[:m] - res.x[m:]) * p_scale
    residual = float(np.abs(B @ f + p).max(initial=0.0))
    return f, float(np.sum(np.abs(f) * ell)), residual


class TrussLP(Node):
    type_id = "TrussLP"
    version = 1
    doc = """The paper's final round of direct optimization of a 2D truss (section 2.3, step 4): on the
    fixed topology and geometry of the structure, the member forces that balance its vertex loads with
    the least sum |f| l (a linear program, HiGHS). The volume of steel is sum |f| l / sigma (Prop. 2)."""
    inputs = {"structure": Input("Structure", "a planar truss with vertex loads (Planarize in truss2d mode)")}
    outputs = {"structure": Output("Structure", "the same truss with the least-volume member forces")}
    params = {
        "add_cell_diagonals": Param("bool", default=False,
                                doc="also offer the diagonals of every face as members; the LP keeps those it needs "
                                    "(the truss is then no longer a pure quad net, but follows the stress where the "
                                    "net's isolines miss the loaded corners)"),
        "allowable_stress_pa": Param("float", default=235e6, min=1.0, unit="Pa",
                                     doc="limit stress |sigma_min| = |sigma_max| for the volume sum |f| l / sigma"),
        "density_kg_per_m3": Param("float", default=7850.0, min=0.0, unit="kg/m^3",
                                   doc="material density for the mass of the fully stressed truss"),
    }

    def run(self, ctx, structure, add_cell_diagonals, allowable_stress_pa, density_kg_per_m3):
        V, E = structure["V"], structure["edges"]
        n_quad_net = len(E)
        if add_cell_diagonals:
            E = np.r_[E, cell_diagonals(structure["face_vertices"], structure["face_offsets"], E)]
        if np.abs(V[:, 2]).max(initial=0.0) > 1e-9 * max(1.0, float(np.ptp(V[:, :2]))):
            raise NodeError("TrussLP needs a planar truss (z = 0); got a structure with heights", input="structure")
        loads = structure["vertex_load"][:, :2]
        try:
            f, sum_fl, residual = min_volume_forces(V, E, loads)
        except ValueError as e:
            raise NodeError(str(e), input="structure") from None
        ell0 = np.linalg.norm(V[structure["edges"][:, 1], :2] - V[structure["edges"][:, 0], :2], axis=1)
        before = float(np.sum(np.abs(structure["axial_force"]) * ell0))
        if add_cell_diagonals:  # keep the net's members and the diagonals the LP uses
            keep = np.r_[np.ones(n_quad_net, bool), np.abs(f[n_quad_net:]) > 1e-9 * np.abs(f).max(initial=1e-300)]
            E, f = E[keep], f[keep]
        ell = np.linalg.norm(V[E[:, 1], :2] - V[E[:, 0], :2], axis=1)
        out = dict(structure)
        out["edges"] = E
        out["axial_force"] = f
        out["force_density"] = f / ell
        B, _ = equilibrium_operator(V, E)
        out["residual"] = np.linalg.norm((B @ f).reshape(-1, 2) + loads, axis=1)
        total = float(np.linalg.norm(loads, axis=1).sum())
        metrics = {
            "sum_abs_f_l_n_m": sum_fl, "sum_abs_f_l_before_n_m": before,
            "volume_m3": sum_fl / allowable_stress_pa, "mass_kg": density_kg_per_m3 * sum_fl / allowable_stress_pa,
            "n_members": int(len(E)),
            "n_diagonals_used": int(len(E) - n_quad_net),
            "n_active_members": int(np.sum(np.abs(f) > 1e-9 * max(np.abs(f).max(initial=0.0), 1e-300))),
            "equilibrium_residual_max_n": residual, "equilibrium_residual_rel_max": residual / max(total, 1e-300),
        }
        return {"structure": out}, metrics
