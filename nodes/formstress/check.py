"""Independent check of vertical equilibrium (Equ. (10)) of a shell StressField, on the triangle mesh itself.

This code shares nothing with the optimizer (no fit operators, no optimizer variables): it reads the nodal
design surface z = s and the nodal Airy potential phi of a StressField and treats both as piecewise-linear
functions on the triangles. A piecewise-linear phi is an Airy polyhedron (section 2.2, Fig. 5c): across an
interior edge e_ij its gradient jumps by the dual edge e*_ij, and the kink

    kappa_ij = (grad phi_L - grad phi_R) . (J e_ij / |e_ij|)      (L: triangle left of i->j, J: +90 degrees)

is the horizontal force in the member along e_ij (N), tension positive (phi convex across the edge). The
member's force on vertex i is kappa_ij / |e_ij| * (v_j - v_i) in 3D, so vertical equilibrium of an interior
vertex reads

    r_i = sum_j kappa_ij / |e_ij| (s_j - s_i) - W_i = 0,

W_i the downward load lumped at vertex i (N). This is the weak form of div(S_bar grad s) = F_bar with hat
test functions; it converges to (10) as the mesh is refined.

Loads are recomputed here from the lifted triangles: ``plan_load`` (N/m^2 of plan area), ``surface_load``
(N/m^2 of surface area) and, if ``mu`` > 0, the members' weight mu_w * (|sigma1| + |sigma2|) per surface area
(N/m^2, mu_w = g rho_steel / f_allow in 1/m), each lumped one third per triangle vertex.
"""
from __future__ import annotations

import numpy as np

__all__ = ["airy_kinks", "lumped_loads", "smooth_test_functions", "vertical_equilibrium", "weak_equilibrium"]


def _tri_gradients(V2: np.ndarray, F: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Gradient (nf, 2) of the piecewise-linear interpolant of nodal values f."""
    a, b, c = V2[F[:, 0]], V2[F[:, 1]], V2[F[:, 2]]
    e1, e2 = b - a, c - a
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    d1 = f[F[:, 1]] - f[F[:, 0]]
    d2 = f[F[:, 2]] - f[F[:, 0]]
    # solve [e1; e2] g = [d1; d2]
    gx = (d1 * e2[:, 1] - d2 * e1[:, 1]) / det
    gy = (-d1 * e2[:, 0] + d2 * e1[:, 0]) / det
    return np.c_[gx, gy]


def airy_kinks(V2: np.ndarray, F: np.ndarray, phi: np.ndarray):
    """Interior edges (m, 2) (i, j) and their kinks kappa_ij (N, tension positive) of the PL Airy potential."""
    V2 = np.asarray(V2, dtype=np.float64)[:, :2]
    F = np.asarray(F, dtype=np.int64)
    g = _tri_gradients(V2, F, np.asarray(phi, dtype=np.float64))
    H = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])  # half-edges, face on the left
    face = np.tile(np.arange(len(F)), 3)
    n = len(V2)
    key = H[:, 0] * n + H[:, 1]
    rkey = H[:, 1] * n + H[:, 0]
    order = np.argsort(key)
    pos = np.searchsorted(key[order], rkey)
    pos = np.minimum(pos, len(key) - 1)
    has_twin = key[order][pos] == rkey
    twin = np.where(has_twin, order[pos], -1)
    sel = np.flatnonzero(has_twin & (H[:, 0] < H[:, 1]))
    i, j = H[sel, 0], H[sel, 1]
    fl, fr = face[sel], face[twin[sel]]
    e = V2[j] - V2[i]
    le = np.linalg.norm(e, axis=1)
    Je = np.c_[-e[:, 1], e[:, 0]] / le[:, None]
    kappa = np.sum((g[fl] - g[fr]) * Je, axis=1)
    return np.c_[i, j], kappa


def lumped_loads(V: np.ndarray, F: np.ndarray, plan_load: float = 0.0, surface_load: float = 0.0,
                 mu: float = 0.0, sigma_abs_sum: np.ndarray | None = None,
                 member_load: np.ndarray | None = None) -> np.ndarray:
    """Downward load per vertex (N): one third of each triangle's load (module docstring). ``member_load``
    (optional, (nv,) N/m^2 of surface area) is a members' weight per vertex given directly, e.g. with a minimum
    member weight (nodes.formstress.shell.member_load), averaged over each triangle's vertices."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    surf = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    u, w = (b - a)[:, :2], (c - a)[:, :2]
    plan = 0.5 * np.abs(u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0])
    load_f = plan_load * plan + surface_load * surf
    if mu and sigma_abs_sum is not None:
        load_f = load_f + mu * surf * np.asarray(sigma_abs_sum)[F].mean(1)
    if member_load is not None:
        load_f = load_f + surf * np.asarray(member_load, dtype=np.float64)[F].mean(1)
    return np.bincount(F.ravel(), weights=np.repeat(load_f / 3.0, 3), minlength=len(V))


def vertical_equilibrium(V: np.ndarray, F: np.ndarray, phi: np.ndarray, loads: np.ndarray,
                         boundary_vertex: np.ndarray) -> dict:
    """Vertical equilibrium residuals r_i (N) of the interior vertices (module docstring) and summaries.

    Returns {"residual": (n,) with 0 on the boundary, "total_load_n", "interior_load_n",
    "l1_relative": sum_interior |r_i| / total load, "sum_relative": |sum_interior r_i| / total load,
    "max_relative": max |r_i| / mean interior vertex load}.
    """
    V = np.asarray(V, dtype=np.float64)
    E, kappa = airy_kinks(V[:, :2], F, phi)
    i, j = E[:, 0], E[:, 1]
    le = np.linalg.norm(V[j, :2] - V[i, :2], axis=1)
    w = kappa / le
    dz = V[j, 2] - V[i, 2]
    n = len(V)
    up = np.bincount(i, weights=w * dz, minlength=n) + np.bincount(j, weights=-w * dz, minlength=n)
    r = up - np.asarray(loads, dtype=np.float64)
    inner = ~np.asarray(boundary_vertex, dtype=bool)
    r = np.where(inner, r, 0.0)
    total = float(np.sum(loads))
    inner_load = float(np.sum(np.asarray(loads)[inner]))
    mean_load = inner_load / max(int(inner.sum()), 1)
    return {
        "residual": r, "total_load_n": total, "interior_load_n": inner_load,
        "l1_relative": float(np.abs(r).sum() / total), "sum_relative": float(abs(r.sum()) / total),
        "max_relative": float(np.abs(r).max() / mean_load),
    }


def smooth_test_functions(V2: np.ndarray, boundary_polygon: np.ndarray, ramp: float = 0.1) -> np.ndarray:
    """Smooth test functions (k, n) vanishing on the boundary: psi_k = min(1, d / (ramp L)) * m_k(X, Y), with d the
    distance to the boundary polygon, L the largest bounding-box side, and m_k in {1, X, Y, X^2, XY, Y^2,
    cos(pi X), cos(pi Y), sin(pi X) sin(pi Y)} (X, Y in [-1, 1] over the bounding box)."""
    V2 = np.asarray(V2, dtype=np.float64)[:, :2]
    P = np.asarray(boundary_polygon, dtype=np.float64)
    lo, hi = P.min(0), P.max(0)
    L = float((hi - lo).max())
    a, b = P, np.roll(P, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("nkd,kd->nk", V2[:, None, :] - a[None], ab) / (ab * ab).sum(1), 0.0, 1.0)
    d = np.linalg.norm(V2[:, None, :] - (a[None] + t[..., None] * ab[None]), axis=2).min(1)
    c = np.minimum(1.0, d / (ramp * L))
    X, Y = ((V2 - lo) / (hi - lo) * 2 - 1).T
    modes = [np.ones_like(X), X, Y, X * X, X * Y, Y * Y, np.cos(np.pi * X), np.cos(np.pi * Y),
             np.sin(np.pi * X) * np.sin(np.pi * Y)]
    return np.array([c * m for m in modes])


def weak_equilibrium(V: np.ndarray, F: np.ndarray, phi: np.ndarray, loads: np.ndarray, boundary_vertex: np.ndarray,
                     boundary_polygon: np.ndarray) -> dict:
    """Weak form of (10) with smooth test functions psi_k vanishing on the boundary (:func:`smooth_test_functions`):

        e_k = |sum_i psi_k(v_i) r_i| / sum_i |psi_k(v_i)| W_i

    where r_i are the vertex residuals of :func:`vertical_equilibrium` (the Airy-polyhedron network of the
    piecewise-linear s, phi). For piecewise-linear fields the weak form with a test function psi reduces to
    sum_e kappa_e (s_j - s_i)(psi_j - psi_i)/|e| + int F psi = 0, i.e. exactly this sum. Returns
    {"max_relative": max_k e_k, "per_test": [e_k], "l1_vertex_relative", "sum_relative"}."""
    ve = vertical_equilibrium(V, F, phi, loads, boundary_vertex)
    psi = smooth_test_functions(np.asarray(V)[:, :2], boundary_polygon)
    psi[:, np.asarray(boundary_vertex, dtype=bool)] = 0.0
    r = ve["residual"]
    W = np.asarray(loads, dtype=np.float64)
    e = np.abs(psi @ r) / (np.abs(psi) @ W)
    return {"max_relative": float(e.max()), "per_test": e.tolist(), "l1_vertex_relative": ve["l1_relative"],
            "sum_relative": ve["sum_relative"], "total_load_n": ve["total_load_n"]}
