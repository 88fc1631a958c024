"""Ground-structure layout optimization: the plastic minimum-volume truss (Dorn, Gomory, Greenberg
1964), with the member-adding scheme of Gilbert and Tyas (2003); LPs solved by HiGHS (scipy).

Problem: nodes on a grid inside the polygon, on its edges and at its vertices; potential members
between node pairs whose segment lies inside the closed domain; unknown member forces q
(tension positive). Minimize  Σ ℓ_e |q_e|  subject to nodal equilibrium  Σ_e q_e (x_j - x_i)/ℓ_e + f_i = 0
at every node. With limit stress σ for both signs the truss volume is Σ ℓ|q| / σ; the functions here
return Σ ℓ|q| (N·m), the quantity the Airy-potential formulation also measures (∫|σ₁|+|σ₂| dA plus
boundary members).

Member adding: solve on a short-member subset; the LP duals u (virtual displacements) give the
virtual strain ε_e = (u_j - u_i)·(x_j - x_i)/ℓ_e² of every potential member; members with |ε_e| > 1
would lower the volume, so the most violated ones are added and the LP re-solved, until no potential
member violates the dual bound: then the subset optimum equals the full ground-structure optimum.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

_METHOD = "highs"  # dual simplex: vertex duals; used for the member-adding rounds and small LPs

__all__ = ["equilibrium_matrix", "ground_nodes", "layout_optimize", "min_volume_fixed_topology"]


def equilibrium_matrix(X: np.ndarray, edges: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """B (2n, m) with B q = Σ member forces on the nodes (x rows then y rows interleaved: 2i, 2i+1),
    and the member lengths ℓ (m,)."""
    X = np.asarray(X, dtype=np.float64)
    E = np.asarray(edges, dtype=np.int64)
    d = X[E[:, 1]] - X[E[:, 0]]
    ell = np.linalg.norm(d, axis=1)
    if np.any(ell <= 0):
        raise ValueError("zero-length member")
    c = d / ell[:, None]
    m = len(E)
    cols = np.repeat(np.arange(m), 4)
    rows = np.c_[2 * E[:, 0], 2 * E[:, 0] + 1, 2 * E[:, 1], 2 * E[:, 1] + 1].ravel()
    vals = np.c_[c[:, 0], c[:, 1], -c[:, 0], -c[:, 1]].ravel()
    return sp.csr_matrix((vals, (rows, cols)), shape=(2 * len(X), m)), ell


def _lp(B, ell, f, method=None):
    """min ℓᵀ(q⁺ + q⁻) s.t. B(q⁺ - q⁻) = -f, q± >= 0. Returns (q, volume, duals u (2n,))."""
    m = B.shape[1]
    A = sp.hstack([B, -B]).tocsc()
    c = np.r_[ell, ell]
    res = linprog(c, A_eq=A, b_eq=-np.asarray(f, dtype=np.float64).ravel(), bounds=(0, None),
                  method=method or _METHOD)
    if res.status != 0:
        raise ValueError(f"layout LP failed: {res.message}")
    q = res.x[:m] - res.x[m:]
    u = np.asarray(res.eqlin.marginals)
    return q, float(res.fun), u


class _WarmLP:
    """The member-adding LP as one persistent HiGHS model (highspy): members are added as column pairs
    (q⁺, q⁻) and every re-solve starts from the previous optimal basis (new columns enter non-basic at
    0, so the basis stays primal feasible), instead of solving each round's LP from scratch."""

    def __init__(self, n_rows: int, f: np.ndarray):
        import highspy

        self._hs = highspy
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("solver", "simplex")
        b = -np.asarray(f, dtype=np.float64).ravel()
        h.addRows(n_rows, b, b, 0, np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0))
        self.h = h
        self.m = 0
        self._blocks = []

    def add(self, B: sp.spmatrix, ell: np.ndarray) -> None:
        self._blocks.append((self.m, len(ell)))
        A = sp.hstack([B, -B]).tocsc()
        k = A.shape[1]
        self.h.addCols(k, np.r_[ell, ell], np.zeros(k), np.full(k, self._hs.kHighsInf), A.nnz,
                       A.indptr[:-1].astype(np.int32), A.indices.astype(np.int32), A.data)
        self.m += len(ell)

    def solve(self, order: np.ndarray):
        """order: the member ids in the order they were added. Returns (q in that order, volume, duals)."""
        self.h.run()
        st = self.h.getModelStatus()
        if st != self._hs.HighsModelStatus.kOptimal:
            raise ValueError(f"layout LP failed: {self.h.modelStatusToString(st)}")
        sol = self.h.getSolution()
        x = np.asarray(sol.col_value)
        # columns were added in blocks [q+ of block, q- of block]: undo the interleaving
        q = np.empty(self.m)
        pos = 0
        for start, k in self._blocks:
            q[start:start + k] = x[pos:pos + k] - x[pos + k:pos + 2 * k]
            pos += 2 * k
        return q, float(self.h.getInfo().objective_function_value), np.asarray(sol.row_dual)


def min_volume_fixed_topology(V2, edges, loads) -> tuple[np.ndarray, float]:
    """The LP of the paper's step 4 on a GIVEN truss: member forces q (m,) (N, tension positive)
    minimizing Σ ℓ|q| subject to equilibrium with the nodal loads (n,2) (N); returns (q, Σ|q|ℓ).
    Raises ValueError if the truss cannot carry the loads."""
    X = np.asarray(V2, dtype=np.float64)[:, :2]
    B, ell = equilibrium_matrix(X, edges)
    q, vol, _ = _lp(B, ell, np.asarray(loads, dtype=np.float64)[:, :2])
    return q, vol


def ground_nodes(polygon, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Grid nodes (spacing h) strictly inside the polygon, points along every edge at spacing <= h, and the
    polygon vertices (first, in polygon order). Returns (X (N,2), polygon vertex ids (n,))."""
    import shapely

    P = np.asarray(polygon, dtype=np.float64)
    n = len(P)
    poly = shapely.Polygon(P)
    pts = [P]
    for i in range(n):  # few polygon edges
        a, b = P[i], P[(i + 1) % n]
        k = max(1, int(np.ceil(np.linalg.norm(b - a) / spacing - 1e-9)))
        t = np.arange(1, k) / k
        pts.append(a + t[:, None] * (b - a))
    lo, hi = P.min(0), P.max(0)
    gx = np.arange(lo[0] + spacing / 2, hi[0], spacing)
    gy = np.arange(lo[1] + spacing / 2, hi[1], spacing)
    G = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
    inside = shapely.contains_xy(poly, G[:, 0], G[:, 1])
    G = G[inside]
    # drop grid points too close to the boundary (they make tiny members)
    dist = shapely.distance(poly.exterior, shapely.points(G))
    pts.append(G[dist > 0.25 * spacing])
    return np.vstack(pts), np.arange(n)


def _inside(poly_prepared, X, pairs):
    import shapely

    if len(pairs) == 0:
        return np.zeros(0, bool)
    lines = shapely.linestrings(np.stack([X[pairs[:, 0]], X[pairs[:, 1]]], axis=1))
    return shapely.covers(poly_prepared, lines)


def layout_optimize(polygon, forces, spacing: float, *, method: str = "auto", full_max_pairs: int = 400_000,
                    initial_radius: float = 1.5, max_rounds: int = 60,
                    add_fraction: float = 2.0, min_add: int = 5000, tol: float = 1e-3,
                    max_pairs: int = 12_000_000) -> dict:
    """Minimum Σ ℓ|q| truss in the polygon carrying the vertex forces (n,2) (N, self-equilibrated).

    spacing: grid spacing h (m). Returns dict(volume = Σ|q|ℓ (N·m), nodes (N,2), members (k,2) with
    |q| > 1e-9 max|q|, forces (k,) N, n_nodes, n_potential_members, n_members_lp, rounds, converged,
    time_s). The result is the optimum over ALL node pairs whose segment lies in the closed polygon.
    method: "full" solves one LP over every inside pair (HiGHS interior point; faster on these
    degenerate problems, where member adding needs many rounds), "adding" uses member adding with the
    dual check over every pair, on one persistent HiGHS model warm-started from the previous basis
    (:class:`_WarmLP`; 2x faster than one full LP at 636 nodes, 1168 nodes in ~30 s, 2184 in ~2.5 min),
    "auto" = full up to ``full_max_pairs`` pairs."""
    import shapely

    t0 = time.perf_counter()
    P = np.asarray(polygon, dtype=np.float64)
    fo = np.asarray(forces, dtype=np.float64)
    X, pv = ground_nodes(P, spacing)
    N = len(X)
    f = np.zeros((N, 2))
    f[pv] = fo
    poly = shapely.Polygon(P)
    shapely.prepare(poly)
    npairs = N * (N - 1) // 2
    if npairs > max_pairs:
        raise ValueError(f"{N} nodes give {npairs} potential members (> {max_pairs}); use a larger spacing")
    I, Jx = np.triu_indices(N, k=1)
    d = X[Jx] - X[I]
    L2 = np.einsum("ij,ij->i", d, d)
    if method not in ("auto", "full", "adding"):
        raise ValueError(f"method must be 'auto', 'full' or 'adding', got {method!r}")
    if method == "full" or (method == "auto" and npairs <= full_max_pairs):
        ok = _inside(poly, X, np.c_[I, Jx])
        E = np.c_[I[ok], Jx[ok]]
        B, ell = equilibrium_matrix(X, E)
        q, vol, _ = _lp(B, ell, f, method="highs-ipm")
        keep = np.abs(q) > 1e-9 * max(np.abs(q).max(), 1e-300)
        return {"volume": vol, "lower_bound": vol, "nodes": X, "members": E[keep], "forces": q[keep],
                "n_nodes": int(N), "n_potential_members": int(npairs), "n_members_lp": int(len(E)), "rounds": 1,
                "converged": True, "method": "full", "time_s": time.perf_counter() - t0}
    # start: short members, inside the domain
    loaded = np.zeros(N, bool)
    loaded[pv[np.linalg.norm(fo, axis=1) > 0]] = True
    # short members, plus every member at a loaded node (so that each load can be carried at all)
    short = np.flatnonzero((L2 <= (initial_radius * spacing * 1.0001) ** 2) | loaded[I] | loaded[Jx])
    ok = _inside(poly, X, np.c_[I[short], Jx[short]])
    active = short[ok]
    checked = np.zeros(npairs, bool)  # pairs known to be inside (or outside)
    valid = np.zeros(npairs, bool)
    checked[short] = True
    valid[short[ok]] = True
    rounds, converged = 0, False
    lp = _WarmLP(2 * N, f)
    order = active.copy()  # member ids in the order their columns were added
    B, ell = equilibrium_matrix(X, np.c_[I[order], Jx[order]])
    lp.add(B, ell)
    in_lp = np.zeros(npairs, bool)
    in_lp[order] = True
    while rounds < max_rounds:
        rounds += 1
        try:
            q, vol, u = lp.solve(order)
        except ValueError:
            if rounds > 1:
                raise
            # the start set cannot carry the loads (e.g. nodes in acute corners): add all inside pairs
            allp = np.flatnonzero(~checked)
            checked[allp] = True
            valid[allp] = _inside(poly, X, np.c_[I[allp], Jx[allp]])
            new = np.flatnonzero(valid & ~in_lp)
            B, ell = equilibrium_matrix(X, np.c_[I[new], Jx[new]])
            lp.add(B, ell)
            order = np.r_[order, new]
            in_lp[new] = True
            q, vol, u = lp.solve(order)
        E_lp = np.c_[I[order], Jx[order]]
        U = u.reshape(N, 2)
        # virtual strain of every pair; the dual constraints are |B_eᵀ u| <= ℓ_e
        eps = np.abs(np.einsum("ij,ij->i", U[I] - U[Jx], d)) / L2
        cand = np.flatnonzero((eps > 1 + tol) & ~in_lp)
        if cand.size:
            new = cand[~checked[cand]]
            if new.size:
                checked[new] = True
                valid[new] = _inside(poly, X, np.c_[I[new], Jx[new]])
            cand = cand[valid[cand]]
        if cand.size == 0:
            converged = True
            break
        # add the most violated members (a fraction of the active set, at least min_add)
        k = max(min_add, int(add_fraction * len(order)))
        take = cand[np.argsort(-eps[cand])[:k]]
        B, ell = equilibrium_matrix(X, np.c_[I[take], Jx[take]])
        lp.add(B, ell)
        order = np.r_[order, take]
        in_lp[take] = True
    keep = np.abs(q) > 1e-9 * max(np.abs(q).max(), 1e-300)
    # dual bound: scaling the duals by 1/max(1, max ε) over the checked-inside pairs gives a feasible dual
    # point of the LP restricted to those pairs; unchecked pairs all had ε <= 1 + tol
    lower = vol / (1.0 + tol) if converged else None
    return {"volume": vol, "lower_bound": lower, "nodes": X, "members": E_lp[keep], "forces": q[keep],
            "n_nodes": int(N), "n_potential_members": int(npairs), "n_members_lp": len(E_lp),
            "rounds": rounds, "converged": converged, "method": "adding", "time_s": time.perf_counter() - t0}
