"""TrussLP: the paper's "final round of direct optimization" of a 2D truss (section 2.3, step 4).

On a truss of FIXED topology and geometry (the quad mesh along the principal stress directions of the
optimal Airy potential, after QuadExtract and Planarize), find the member forces that balance the
boundary loads with the least volume, i.e. with the least

    Σ_e |f_e| ℓ_e                                                      (Equ. (1), Prop. 2)

subject to nodal equilibrium  Σ_{e ∋ i} f_e u_ie + p_i = 0  at every vertex, u_ie the unit vector from
vertex i along member e. With f = f⁺ - f⁻, f± ≥ 0, this is a linear program, solved with HiGHS (scipy).
By Michell's theorem (Prop. 2) the optimal volume is Σ|f|ℓ / σ when every member is fully stressed at
|σ^min| = |σ^max| = σ.

A quad net alone is a mechanism (2n - m - 3 > 0 internal modes, :func:`mechanism_report`): it carries
the loads only in the geometry Planarize tuned, with a unique force state; the cell diagonals
(:func:`cell_diagonals`) make it rigid and give the LP a choice. The paper's direct optimization also
moves the nodes: :func:`optimize_truss_geometry` minimizes Σ|f|ℓ over positions and forces together
(sequential linear programming with a trust region; the envelope-theorem gradient
:func:`volume_gradient` for the steepest-descent variant). docs/truss2d.md has the derivations and figures.

The LP is kept apart from the layout-optimization oracle (nodes/oracle/layout.py) on purpose: the oracle
checks this pipeline and must not share its code.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output
from nodegraph.options import option

__all__ = [
    "TrussInputError",
    "TrussLP",
    "TrussLPOptions",
    "boundary_glide",
    "add_members_by_duals",
    "add_near_members",
    "cell_diagonals",
    "domain_rows",
    "equilibrium_operator",
    "geometric_stiffness",
    "inside_tolerance",
    "max_outside_distance",
    "members_inside",
    "mechanism_report",
    "merge_coincident_vertices",
    "min_volume_forces",
    "optimize_truss_geometry",
    "snap_to_polygon",
    "truss_lp",
    "volume_gradient",
]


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
    p = np.asarray(loads, dtype=np.float64)[:, :2].ravel()
    f, vol, _, _ = _lp(V2, edges, p)
    B, _ = equilibrium_operator(V2, edges)
    return f, vol, float(np.abs(B @ f + p).max(initial=0.0))


def _lp(V2: np.ndarray, edges: np.ndarray, p: np.ndarray, polish: bool = True):
    """The least-volume LP at fixed geometry with its duals: (f, V = Σ|f|ℓ, λ (n,2), ℓ); ValueError if
    infeasible. λ = ∂V/∂b for the constraint B f = b = -p (HiGHS marginals rescaled to N*m / N = m):
    a virtual displacement field with |t_e·(λ_i - λ_j)| <= ℓ_e, equality on the active members."""
    B, ell = equilibrium_operator(V2, edges)
    m = B.shape[1]
    # solve in units of the largest load and the longest member (HiGHS' tolerances are absolute)
    p_scale = max(float(np.abs(p).max(initial=0.0)), 1e-300)
    l_scale = float(ell.max())
    c, A = np.r_[ell, ell] / l_scale, sp.hstack([B, -B]).tocsr()
    res = linprog(c, A_eq=A, b_eq=-p / p_scale, bounds=(0, None), method="highs")
    if res.status != 0:
        # HiGHS' presolve can call a feasible but badly conditioned problem (very short boundary members)
        # infeasible; the plain simplex decides it
        res = linprog(c, A_eq=A, b_eq=-p / p_scale, bounds=(0, None), method="highs", options={"presolve": False})
    if res.status != 0:
        raise ValueError(f"no member forces balance the loads on this truss (HiGHS: {res.message})")
    f = (res.x[:m] - res.x[m:]) * p_scale
    if polish:
        f = _polish(B, f, p)
    lam = np.asarray(res.eqlin.marginals, dtype=np.float64).reshape(-1, 2) * l_scale
    return f, float(np.sum(np.abs(f) * ell)), lam, ell


def _polish(B: sp.csr_matrix, f: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Remove HiGHS' equilibrium residual r = B f + p (its feasibility tolerance is 1e-7 of the scaled
    load): the least-norm correction δf = B_Aᵀ y, (B_A B_Aᵀ + εI) y = -r, on the members A that carry
    force (their signs do not change for a correction this small), else on all members; two passes of
    refinement with one sparse LU. Keeps the better f."""
    import scipy.sparse.linalg as spla

    r = B @ f + p
    best, best_r = f, float(np.abs(r).max(initial=0.0))
    scale = max(float(np.abs(p).max(initial=0.0)), 1e-300)
    if best_r <= 1e-13 * scale:
        return f
    act = np.abs(f) > 1e-9 * max(float(np.abs(f).max(initial=0.0)), 1e-300)
    for cols in (np.flatnonzero(act), np.arange(len(f))):
        if not len(cols):
            continue
        BA = B[:, cols].tocsr()
        M = (BA @ BA.T).tocsc()
        eps = 1e-12 * max(float(M.diagonal().max(initial=0.0)), 1e-300)
        try:
            lu = spla.splu((M + eps * sp.identity(M.shape[0], format="csc")).tocsc())
        except RuntimeError:
            continue
        g = f.copy()
        for _ in range(3):
            r = B @ g + p
            g[cols] -= BA.T @ lu.solve(r)
        rg = float(np.abs(B @ g + p).max(initial=0.0))
        if rg < best_r:
            best, best_r = g, rg
        if best_r <= 1e-12 * scale:
            break
    return best


def signed_area_2d(P: np.ndarray) -> float:
    """Shoelace area (m²) of a polygon (k,2), positive when counter-clockwise."""
    x, y = P[:, 0], P[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _lp_or_none(V2, edges, p, polish=True):
    try:
        return _lp(V2, edges, p, polish=polish)
    except ValueError:
        return None


def volume_gradient(V2: np.ndarray, edges: np.ndarray, f: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """dV/dx (n,2) of the LP optimum V(x) = min {Σ|f_e|ℓ_e(x) : B(x) f = -p} by the envelope theorem:
    dV/dx = ∂/∂x [Σ|f|ℓ(x) - λᵀ B(x) f] at the optimal (f, λ) of :func:`_lp`. With t_e = (x_j - x_i)/ℓ_e,
    (B f)_i = Σ f_e t_e, (B f)_j = -Σ f_e t_e, so λᵀ B f = Σ_e f_e t_e·(λ_i - λ_j) and, per member,

        ∂/∂x_j = |f| t - f (I - t tᵀ)(λ_i - λ_j) / ℓ,     ∂/∂x_i = -∂/∂x_j.

    (Exact where the LP optimum is unique and non-degenerate; a subgradient otherwise.)"""
    V2 = np.asarray(V2, dtype=np.float64)[:, :2]
    E = np.asarray(edges, dtype=np.int64)
    d = V2[E[:, 1]] - V2[E[:, 0]]
    ell = np.linalg.norm(d, axis=1)
    t = d / ell[:, None]
    dl = lam[E[:, 0]] - lam[E[:, 1]]
    perp = dl - np.sum(dl * t, axis=1)[:, None] * t
    gj = np.abs(f)[:, None] * t - (f / ell)[:, None] * perp
    g = np.zeros_like(V2)
    np.add.at(g, E[:, 1], gj)
    np.add.at(g, E[:, 0], -gj)
    return g


def _face_corner_areas(V2, fv, fo):
    """Twice the signed area of every face (shoelace); per corner (prev, v, next) the cross product of its
    two edge vectors and the product of their lengths (cross / product = sine of the turning angle)."""
    nf = len(fo) - 1
    sizes = np.diff(fo)
    face = np.repeat(np.arange(nf), sizes)
    pos = np.arange(len(fv)) - fo[face]
    nxt = fv[fo[face] + (pos + 1) % sizes[face]]
    prv = fv[fo[face] + (pos - 1) % sizes[face]]
    a, b, c = V2[prv], V2[fv], V2[nxt]
    corner = (b[:, 0] - a[:, 0]) * (c[:, 1] - b[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - b[:, 0])
    cross = V2[fv, 0] * V2[nxt, 1] - V2[fv, 1] * V2[nxt, 0]
    prod = np.linalg.norm(b - a, axis=1) * np.linalg.norm(c - b, axis=1)
    return np.bincount(face, cross, minlength=nf), corner, prod


def _fold_jacobians(V2, fv, fo):
    """Jacobians (w.r.t. the flattened vertex coordinates, (·, 2n) sparse) of the corner cross products
    c = (b - a) × (c - b) and of twice the face areas of :func:`_face_corner_areas`, with their values.
    ∂c/∂a = -(w_y, -w_x), ∂c/∂b = (w_y, -w_x) - (-u_y, u_x), ∂c/∂c = (-u_y, u_x) for u = b - a, w = c - b;
    ∂(2A)/∂x_i = y_{i+1} - y_{i-1}, ∂(2A)/∂y_i = x_{i-1} - x_{i+1}."""
    n2, nc = 2 * len(V2), len(fv)
    nf = len(fo) - 1
    sizes = np.diff(fo)
    face = np.repeat(np.arange(nf), sizes)
    pos = np.arange(nc) - fo[face]
    nxt = fv[fo[face] + (pos + 1) % sizes[face]]
    prv = fv[fo[face] + (pos - 1) % sizes[face]]
    u, w = V2[fv] - V2[prv], V2[nxt] - V2[fv]
    du = np.c_[w[:, 1], -w[:, 0]]
    dw = np.c_[-u[:, 1], u[:, 0]]
    rows = np.tile(np.arange(nc), 6)
    cols = np.r_[2 * prv, 2 * prv + 1, 2 * fv, 2 * fv + 1, 2 * nxt, 2 * nxt + 1]
    vals = np.r_[-du[:, 0], -du[:, 1], du[:, 0] - dw[:, 0], du[:, 1] - dw[:, 1], dw[:, 0], dw[:, 1]]
    Dc = sp.csr_matrix((vals, (rows, cols)), shape=(nc, n2))
    Da = sp.csr_matrix((np.r_[V2[nxt, 1] - V2[prv, 1], V2[prv, 0] - V2[nxt, 0]],
                        (np.tile(face, 2), np.r_[2 * fv, 2 * fv + 1])), shape=(nf, n2))
    area, corner, _ = _face_corner_areas(V2, fv, fo)
    return Dc, Da, corner, area


def geometric_stiffness(V2: np.ndarray, edges: np.ndarray, f: np.ndarray) -> sp.csr_matrix:
    """G (2n, 2n) = ∂(B(x) f)/∂x at fixed member forces f: the change of the vertex resultants when the
    vertices move. Per member e = (i, j) with K_e = f_e (I - t tᵀ)/ℓ_e (∂t/∂x_j = (I - t tᵀ)/ℓ):
    G[i,i] = G[j,j] = -K_e, G[i,j] = G[j,i] = +K_e (minus the usual geometric stiffness matrix)."""
    V2 = np.asarray(V2, dtype=np.float64)[:, :2]
    E = np.asarray(edges, dtype=np.int64)
    d = V2[E[:, 1]] - V2[E[:, 0]]
    ell = np.linalg.norm(d, axis=1)
    t = d / ell[:, None]
    K = (np.asarray(f, np.float64) / ell)[:, None, None] * (np.eye(2)[None] - t[:, :, None] * t[:, None, :])
    rows, cols, vals = [], [], []
    for a, b, s in ((0, 0, -1.0), (1, 1, -1.0), (0, 1, 1.0), (1, 0, 1.0)):  # the four 2x2 blocks
        for r in range(2):
            for c in range(2):
                rows.append(2 * E[:, a] + r)
                cols.append(2 * E[:, b] + c)
                vals.append(s * K[:, r, c])
    n2 = 2 * len(V2)
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n2, n2))


def _reflex_corners(P: np.ndarray) -> np.ndarray:
    """Indices of the re-entrant corners (interior angle > 180 deg) of a counter-clockwise polygon."""
    e1, e2 = P - np.roll(P, 1, axis=0), np.roll(P, -1, axis=0) - P
    return np.flatnonzero(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0)


def domain_rows(X: np.ndarray, edges: np.ndarray, movable: np.ndarray, polygon: np.ndarray, reach: float,
                margin: float = 0.0, member_movable: np.ndarray | None = None) -> tuple[sp.csr_matrix, np.ndarray]:
    """Linear inequalities G δx <= h (δx the flattened vertex moves, (2n,)) that keep the truss in the
    closed counter-clockwise polygon for moves up to ``reach`` (m) per vertex: a convex inner
    approximation of the domain near the current geometry X (n,2). ``movable`` (n,) bool: the vertices
    that move freely in the plane; ``member_movable`` (default ``movable``): the vertices that move at all
    (with the gliding ones), for the member rows.

    * A movable vertex v within ``reach`` of polygon edge k = (a, b), on its inner side, whose nearest
      point on the edge is not a re-entrant corner: n_k·(x_v + δx_v - a) <= 0 (n_k the outward normal).
    * A movable vertex within ``reach`` of a re-entrant corner c (the domain there is the union of the two
      half-planes of its edges): the half-plane of the two in which v lies deeper.
    * A member e = (i, j) within ``reach`` of a re-entrant corner c that is not one of its ends keeps c on
      its side: σ w(x) >= min(margin, σ w(x_now)) (margin in m², for the quadratic remainder
      δd × δu of the linearization) with w = d × u, d = x_j - x_i, u = c - x_i,
      linearized: ∂w/∂x_j = (u_y, -u_x), ∂w/∂x_i = ((x_j - c)_y, -(x_j - c)_x) (from ∂w/∂d = (u_y, -u_x),
      ∂w/∂u = (-d_y, d_x), δd = δu = -δx_i); σ = the sign of w now, or, for a member through c, the
      side d × o of the corner's outward direction o (the sum of its two edges' outward normals).

    A segment with both ends in the polygon leaves it only around a re-entrant corner, so these rows
    (with the exact check of the trial geometry, :func:`members_inside`) keep every member inside."""
    P = np.asarray(polygon, dtype=np.float64)[:, :2]
    X = np.asarray(X, dtype=np.float64)[:, :2]
    E = np.asarray(edges, dtype=np.int64)
    n = len(X)
    frame = _polygon_frame(P)
    rows, cols, vals, rhs = [], [], [], []
    nr = _vertex_domain_rows(X, np.flatnonzero(movable), P, frame, reach, (rows, cols, vals, rhs), 0)
    movable = np.asarray(movable if member_movable is None else member_movable, bool)
    nr = _member_domain_rows(X, E, movable, P, frame, reach, margin, (rows, cols, vals, rhs), nr)
    if nr == 0:
        return sp.csr_matrix((0, 2 * n)), np.zeros(0)
    G = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(nr, 2 * n))
    return G, np.concatenate(rhs)


def _polygon_frame(P: np.ndarray):
    """(edge vectors AB (k,2), edge lengths (k,), outward normals (k,2), re-entrant corner mask (k,)) of a
    counter-clockwise polygon (edge k from corner k to corner k + 1)."""
    AB = np.roll(P, -1, axis=0) - P
    Lk = np.linalg.norm(AB, axis=1)
    nrm = np.c_[AB[:, 1], -AB[:, 0]] / Lk[:, None]              # outward normal of a ccw polygon
    reflex = np.zeros(len(P), bool)
    reflex[_reflex_corners(P)] = True
    return AB, Lk, nrm, reflex


def _vertex_domain_rows(X, mv, P, frame, reach: float, out: tuple, nr: int) -> int:
    """The rows of :func:`domain_rows` for the movable vertices ``mv``: the half-plane of each polygon edge
    within ``reach`` (not at a re-entrant corner), the deeper half-plane at a re-entrant corner within
    ``reach``. Appends to ``out`` = (rows, cols, vals, rhs) from row ``nr``; returns the next row."""
    if not len(mv):
        return nr
    rows, cols, vals, rhs = out
    AB, Lk, nrm, reflex = frame
    k = len(P)
    R = X[mv, None, :] - P[None]                               # (v, k, 2)
    t = np.einsum("vkc,kc->vk", R, AB) / Lk ** 2
    tc = np.clip(t, 0.0, 1.0)
    near = np.linalg.norm(R - tc[..., None] * AB[None], axis=2)
    sd = np.einsum("vkc,kc->vk", R, nrm)                       # outward signed distance to the line
    at_reflex = ((t <= 0) & reflex[None, :]) | ((t >= 1) & reflex[(np.arange(k) + 1) % k][None, :])
    vi, ki = np.nonzero((near < reach) & (sd <= 0) & ~at_reflex)
    rows += [nr + np.arange(len(vi))] * 2
    cols += [2 * mv[vi], 2 * mv[vi] + 1]
    vals += [nrm[ki, 0], nrm[ki, 1]]
    rhs.append(-sd[vi, ki])
    nr += len(vi)
    rc = np.flatnonzero(reflex)  # re-entrant corners: the deeper of the two half-planes
    if len(rc):
        dc = np.linalg.norm(X[mv, None, :] - P[None, rc], axis=2)
        vi, ci = np.nonzero((dc < reach) & (dc > 0))
        c = rc[ci]
        s_in, s_out = sd[vi, (c - 1) % k], sd[vi, c]
        ke = np.where(s_in <= s_out, (c - 1) % k, c)
        rows += [nr + np.arange(len(vi))] * 2
        cols += [2 * mv[vi], 2 * mv[vi] + 1]
        vals += [nrm[ke, 0], nrm[ke, 1]]
        rhs.append(np.maximum(-sd[vi, ke], 0.0))
        nr += len(vi)
    return nr


def _member_domain_rows(X, E, movable, P, frame, reach: float, margin: float, out: tuple, nr: int) -> int:
    """The rows of :func:`domain_rows` for the members with a ``movable`` end: each keeps every re-entrant
    corner within ``reach`` (not one of its ends) on its side, linearized. Appends to ``out`` = (rows, cols,
    vals, rhs) from row ``nr``; returns the next row."""
    _, _, nrm, reflex = frame
    rc, k = np.flatnonzero(reflex), len(P)
    mov_e = movable[E[:, 0]] | movable[E[:, 1]]
    if not (len(rc) and np.any(mov_e)):
        return nr
    rows, cols, vals, rhs = out
    ei = np.flatnonzero(mov_e)
    xi, xj = X[E[ei, 0]], X[E[ei, 1]]
    d = xj - xi
    C = P[rc]
    W = C[None] - xi[:, None]                                   # (e, c, 2)
    tt = np.clip(np.einsum("ecz,ez->ec", W, d) / np.sum(d * d, axis=1)[:, None], 0.0, 1.0)
    dist = np.linalg.norm(W - tt[..., None] * d[:, None], axis=2)
    end = (np.linalg.norm(xi[:, None] - C[None], axis=2) < 1e-9 * reach) | \
          (np.linalg.norm(xj[:, None] - C[None], axis=2) < 1e-9 * reach)
    ee, cc = np.nonzero((dist < reach) & ~end)
    if not len(ee):
        return nr
    e = ei[ee]
    dd, w = d[ee], W[ee, cc]
    cross = dd[:, 0] * w[:, 1] - dd[:, 1] * w[:, 0]
    kk = rc[cc]
    o = nrm[(kk - 1) % k] + nrm[kk]
    side = np.sign(dd[:, 0] * o[:, 1] - dd[:, 1] * o[:, 0])
    scale = np.linalg.norm(dd, axis=1) * np.linalg.norm(w, axis=1)
    sig = np.where(np.abs(cross) > 1e-9 * scale, np.sign(cross), side)
    sig[sig == 0] = 1.0
    cw = C[cc] - X[E[e, 1]]
    gj = np.c_[w[:, 1], -w[:, 0]]          # ∂w/∂x_j
    gi = np.c_[-cw[:, 1], cw[:, 0]]        # ∂w/∂x_i = (d - u)_y, -(d - u)_x with d - u = x_j - c
    for ends, g in ((E[e, 0], gi), (E[e, 1], gj)):
        ok = movable[ends]
        r_ = nr + np.flatnonzero(ok)
        rows += [r_, r_]
        cols += [2 * ends[ok], 2 * ends[ok] + 1]
        vals += [-sig[ok] * g[ok, 0], -sig[ok] * g[ok, 1]]
    rhs.append(sig * cross - np.minimum(margin, np.maximum(sig * cross, 0.0)))
    return nr + len(e)


def optimize_truss_geometry(V2: np.ndarray, edges: np.ndarray, loads: np.ndarray, fixed_mask: np.ndarray, *,
                            polygon: np.ndarray | None = None, glide_edge: np.ndarray | None = None,
                            face_vertices: np.ndarray | None = None, face_offsets: np.ndarray | None = None,
                            iterations: int = 400, move_limit: float = 0.1, min_length_ratio: float = 0.2,
                            tol: float = 1e-4, length_scale: float | None = None, method: str = "slp",
                            move_cost: float = 1e-3, keep_inside: bool = True
                            ) -> tuple[np.ndarray, np.ndarray, dict]:
    """The paper's step 4 on a 2D truss of fixed topology: node positions x AND member forces f that
    minimize V = Σ|f_e|ℓ_e(x) subject to nodal equilibrium B(x) f + p = 0 (section 2.3, step 4; Equ. (1),
    Prop. 2). Loaded vertices and polygon corners stay fixed (``fixed_mask``), boundary vertices glide
    along their polygon edge (``glide_edge``), all others move in the plane.

    At fixed x the LP (:func:`min_volume_forces`) gives the exact V(x) and f. Each iteration proposes a
    step δx inside a trust region (every coordinate moves at most r × the length scale, r <= ``move_limit``,
    length scale default: the mean member length), solves the LP at x + δx and accepts the step only if V
    decreases; r doubles after a step that achieves at least 3/4 of the predicted decrease at the trust
    bound and halves after a rejected or poor step. Step proposals:

    - method "slp" (sequential linear programming): the joint problem linearized at (x, f),
      min Σ ℓ_e(x)|f'_e| + Σ_e |f_e| ∇ℓ_e·δx  s.t.  B(x) f' + G(f) δx + p = 0,  |δx|_∞ <= r L,
      with G = ∂(B f)/∂x (:func:`geometric_stiffness`); an LP in (f', δx) that lets the forces re-route
      while the nodes move. A small cost ``move_cost`` × max|p| × Σ|δx| keeps the vertices whose move does
      not pay (those of unloaded members) in place; it is left out of the predicted decrease. The
      admissibility rules below enter linearized (member lengths, which are convex, from below; corner
      cross products and face areas with a margin), and gliding vertices stay between their edge's ends.
    - method "gradient": steepest descent on V(x) along the envelope-theorem gradient
      (:func:`volume_gradient`), scaled so that the fastest vertex moves r L.

    A trial geometry is rejected (and r halved) when a member gets shorter than min(half its start length,
    ``min_length_ratio`` × length scale) or a face folds (a face's signed area, or a corner that was convex
    by more than 10° at the start, changes sign; faces already inverted at the start are not checked).
    With ``polygon`` and ``keep_inside`` the truss stays in the closed polygon: the linearized rows of
    :func:`domain_rows` in the step LP, and a trial with a member outside (:func:`members_inside`) is
    rejected; free vertices that end a step outside by rounding are put on the boundary.

    Stopping rule (``stopped`` in the history): "stationary" when the step LP predicts no decrease
    (relative 1e-3 ``tol``: the linearized problem is convex, so δx = 0 optimal in the box is optimal for
    every radius: a stationary point of V), "radius" when r falls below 1e-4 × ``move_limit`` (no step
    of any useful length decreases V), "stalled" when 10 accepted steps together gain less than ``tol``
    (relative); all three count as converged. "budget" when ``iterations`` proposals are used up first
    (not converged; the node warns). Every accepted geometry is an exact LP solution: its equilibrium
    residual is that of HiGHS (~1e-9 of the load).

    Returns (V2 (n,2) m, f (m,) N, history dict: volume and radius per accepted step (N*m, units of L),
    radius_final, n_lp, n_rejected_geometry (= n_rejected_short + n_rejected_fold + n_rejected_outside),
    n_rejected_volume, converged, stopped). Raises ValueError if no member forces balance the loads at the
    start geometry."""
    if method not in ("slp", "gradient"):
        raise ValueError(f"method must be 'slp' or 'gradient', got {method!r}")
    X = np.array(V2, dtype=np.float64)[:, :2]
    E = np.asarray(edges, dtype=np.int64)
    p = np.asarray(loads, dtype=np.float64)[:, :2].ravel()
    fixed = np.asarray(fixed_mask, dtype=bool).copy()
    ge = np.full(len(X), -1, np.int64) if glide_edge is None else np.asarray(glide_edge, dtype=np.int64)
    f, vol, lam, ell = _lp(X, E, p)  # ValueError if the start geometry cannot carry the loads
    L = float(length_scale) if length_scale else float(ell.mean())
    red = _reduced_coordinates(fixed, ge, polygon)
    folds = None
    if face_vertices is not None and face_offsets is not None:
        folds = _fold_guard(X, face_vertices, face_offsets, L)
    prob = _GeometryProblem(E=E, p=p, L=L, p_scale=max(float(np.abs(p).max(initial=0.0)), 1e-300), method=method,
                            move_cost=move_cost, fixed=fixed, X0=X.copy(),
                            floor=np.minimum(0.5 * ell, min_length_ratio * L), red=red, folds=folds,
                            domain=_domain_guard(polygon, X, E) if polygon is not None and keep_inside else None)
    hist = {"volume": [vol], "radius": [float(move_limit)], "n_lp": 1, "n_rejected_geometry": 0,
            "n_rejected_short": 0, "n_rejected_fold": 0, "n_rejected_outside": 0, "n_rejected_volume": 0,
            "n_proposals": 0, "converged": False, "stopped": "budget", "method": method}
    if red.k == 0:
        hist["converged"], hist["stopped"] = True, "no_free_vertex"
        hist["radius_final"] = float(move_limit)
        return X, f, hist
    X, f = _trust_region(prob, X, (f, vol, lam), hist, int(iterations), float(move_limit), tol)
    B, ell = equilibrium_operator(X, E)
    f = _polish(B, f, p)  # the trial LPs are not polished: once, at the end
    hist["volume"][-1] = float(np.sum(np.abs(f) * ell))
    return X, f, hist


@dataclass
class _Reduced:
    """Reduced coordinates y of the movable vertices, δx = T δy: two per free vertex (``fi``), one per gliding
    vertex (``gi``: along its polygon edge, from ``a`` over ``seg_len`` in the direction ``tan``)."""

    free: np.ndarray
    fi: np.ndarray
    gi: np.ndarray
    a: np.ndarray | None
    tan: np.ndarray
    seg_len: np.ndarray | None
    T: sp.csr_matrix
    k: int


def _reduced_coordinates(fixed: np.ndarray, ge: np.ndarray, polygon: np.ndarray | None) -> _Reduced:
    """The reduced coordinates of :func:`optimize_truss_geometry` (vertices neither fixed nor gliding are free)."""
    n = len(fixed)
    glide = (ge >= 0) & ~fixed
    free = ~fixed & ~glide
    tan = np.zeros((n, 2))
    a = seg_len = None
    if np.any(glide):
        if polygon is None:
            raise ValueError("glide_edge needs the polygon")
        P = np.asarray(polygon, dtype=np.float64)[:, :2]
        a, b = P[ge[glide]], P[(ge[glide] + 1) % len(P)]
        seg_len = np.linalg.norm(b - a, axis=1)
        tan[glide] = (b - a) / seg_len[:, None]
    fi, gi = np.flatnonzero(free), np.flatnonzero(glide)
    k = 2 * len(fi) + len(gi)
    T = sp.csr_matrix((np.r_[np.ones(2 * len(fi)), tan[gi, 0], tan[gi, 1]],
                       (np.r_[2 * fi, 2 * fi + 1, 2 * gi, 2 * gi + 1],
                        np.r_[np.arange(0, 2 * len(fi), 2), np.arange(1, 2 * len(fi), 2),
                              2 * len(fi) + np.arange(len(gi)), 2 * len(fi) + np.arange(len(gi))])),
                      shape=(2 * n, k))
    return _Reduced(free, fi, gi, a, tan, seg_len, T, k)


@dataclass
class _FoldGuard:
    """The faces' orientation at the start: faces ``good`` keep the sign ``s_ref`` of their area, corners
    ``watch`` (convex by more than 10° at the start) of their cross product."""

    fv: np.ndarray
    fo: np.ndarray
    area0: np.ndarray
    prod0: np.ndarray
    s_ref: float
    good: np.ndarray
    watch: np.ndarray


def _fold_guard(X: np.ndarray, face_vertices, face_offsets, L: float) -> _FoldGuard:
    """The net's orientation is that of most of its area; faces already inverted or of zero area at the start
    (extraction defects, vertices snapped onto one line) are not checked, the others must keep their orientation."""
    fv, fo = np.asarray(face_vertices, np.int64), np.asarray(face_offsets, np.int64)
    area0, corner0, prod0 = _face_corner_areas(X, fv, fo)
    s_ref = 1.0 if area0.sum() >= 0 else -1.0
    good = area0 * s_ref > 1e-6 * L * L
    watch = (corner0 * s_ref > np.sin(np.radians(10.0)) * prod0) & np.repeat(good, np.diff(fo))
    return _FoldGuard(fv, fo, area0, prod0, s_ref, good, watch)


def _folds(g: _FoldGuard, Y: np.ndarray) -> bool:
    """Does a checked face or corner change its orientation at the geometry Y?"""
    area, corner, _ = _face_corner_areas(Y, g.fv, g.fo)
    return bool(np.any(area[g.good] * g.s_ref <= 0) or np.any(corner[g.watch] * g.s_ref <= 0))


def _fold_rows(g: _FoldGuard, X: np.ndarray, T: sp.csr_matrix, rL: float):
    """No fold-over, linearized (rows G δz <= h in the scaled reduced step δy = rL δz): watched corners keep
    c + ∇c·δx >= sin(5°) × (their start edge lengths' product), faces keep 2A + ∇(2A)·δx >= 2A_start / 10."""
    Dc, Da, c_now, a_now = _fold_jacobians(X, g.fv, g.fo)
    Dc = Dc[g.watch] @ T * rL
    Da = Da[g.good] @ T * rL
    G = (-g.s_ref * sp.vstack([Dc, Da])).tocsr()
    h = np.r_[g.s_ref * c_now[g.watch] - np.sin(np.radians(5.0)) * g.prod0[g.watch],
              g.s_ref * a_now[g.good] - 0.1 * np.abs(g.area0[g.good])]
    return G, h


@dataclass
class _DomainGuard:
    """The closed polygon ``Pd`` (counter-clockwise), its inside tolerance, grown polygon and boundary ring."""

    Pd: np.ndarray
    tol_in: float
    grown: object
    ring: object


def _domain_guard(polygon: np.ndarray, X: np.ndarray, E: np.ndarray) -> _DomainGuard:
    """The domain the truss stays in; ValueError if a member leaves it at the start geometry."""
    import shapely

    Pd = np.asarray(polygon, dtype=np.float64)[:, :2]
    if signed_area_2d(Pd) < 0:
        Pd = Pd[::-1]
    tol_in = inside_tolerance(Pd)
    grown = shapely.Polygon(Pd).buffer(tol_in, join_style="mitre", mitre_limit=10.0)
    shapely.prepare(grown)
    inside0 = members_inside(X, E, Pd)
    if not inside0.all():
        raise ValueError(f"{int((~inside0).sum())} member(s) leave the polygon at the start geometry")
    return _DomainGuard(Pd, tol_in, grown, shapely.Polygon(Pd).exterior)


@dataclass
class _GeometryProblem:
    """The fixed data of one :func:`optimize_truss_geometry` run: members, loads p, length scale L, load scale,
    step method and move cost, fixed vertices at their start ``X0``, member length floors, reduced coordinates,
    fold and domain guards (None: not checked)."""

    E: np.ndarray
    p: np.ndarray
    L: float
    p_scale: float
    method: str
    move_cost: float
    fixed: np.ndarray
    X0: np.ndarray
    floor: np.ndarray
    red: _Reduced
    folds: _FoldGuard | None
    domain: _DomainGuard | None


def _place(prob: _GeometryProblem, X: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """The trial geometry X + δx: gliding vertices on their polygon edge (clamped to its end points), fixed
    vertices at their start, free vertices outside the domain by rounding put on its boundary."""
    red = prob.red
    Y = X + dx
    if len(red.gi):
        s = np.clip(np.sum((Y[red.gi] - red.a) * red.tan[red.gi], axis=1), 0.0, red.seg_len)
        Y[red.gi] = red.a + s[:, None] * red.tan[red.gi]
    Y[prob.fixed] = prob.X0[prob.fixed]
    if prob.domain is not None and len(red.fi):
        import shapely

        pts = shapely.points(Y[red.fi])
        out = ~shapely.covers(prob.domain.grown, pts)
        if np.any(out):
            ring = prob.domain.ring
            Y[red.fi[out]] = shapely.get_coordinates(shapely.line_interpolate_point(
                ring, shapely.line_locate_point(ring, pts[out])))
    return Y


def _admissible(prob: _GeometryProblem, Y: np.ndarray) -> str | None:
    """None if the trial geometry is admissible, else the reason ("short" member, "fold", "outside")."""
    E = prob.E
    if np.any(np.linalg.norm(Y[E[:, 1]] - Y[E[:, 0]], axis=1) < prob.floor):
        return "short"
    if prob.folds is not None and _folds(prob.folds, Y):
        return "fold"
    if prob.domain is not None and not members_inside(Y, E, prob.domain.Pd, prob.domain.tol_in).all():
        return "outside"
    return None


def _propose_gradient(prob: _GeometryProblem, X, f, lam, vol: float, r: float):
    """Steepest descent along the envelope-theorem gradient (:func:`volume_gradient`) in the reduced coordinates,
    scaled so that the fastest vertex moves r L: (δx (n,2), predicted V), None at a zero gradient."""
    T = prob.red.T
    g = (T @ (T.T @ volume_gradient(X, prob.E, f, lam).ravel())).reshape(len(X), 2)
    gmax = float(np.abs(g).max())
    if gmax == 0.0:
        return None
    dx = -(r * prob.L / gmax) * g
    return dx, vol + float(np.sum(g * dx))


def _step_bounds(prob: _GeometryProblem, X: np.ndarray, r: float) -> list:
    """Bounds of the step LP's variables (f⁺, f⁻ >= 0; 0 <= z± <= 1): a gliding vertex stays between the end
    points of its polygon edge."""
    red, L = prob.red, prob.L
    up, dn = np.ones(red.k), np.ones(red.k)
    if len(red.gi):
        s_now = np.sum((X[red.gi] - red.a) * red.tan[red.gi], axis=1)
        up[2 * len(red.fi):] = np.clip((red.seg_len - s_now) / (r * L), 0.0, 1.0)
        dn[2 * len(red.fi):] = np.clip(s_now / (r * L), 0.0, 1.0)
    return [(0, None)] * (2 * len(prob.E)) + [(0.0, u_) for u_ in up] + [(0.0, d_) for d_ in dn]


def _stack_rows(A_ub, b_ub, G, h, m: int):
    """Append the step rows G δz <= h (on z⁺ - z⁻; no force columns) to the step LP's inequalities."""
    A = sp.hstack([sp.csr_matrix((G.shape[0], 2 * m)), G, -G]).tocsr()
    return (A, h) if A_ub is None else (sp.vstack([A_ub, A]).tocsr(), np.r_[b_ub, h])


def _step_inequalities(prob: _GeometryProblem, X: np.ndarray, t: np.ndarray, ell_x: np.ndarray, r: float):
    """The admissibility rules of the step LP, linearized: (A_ub, b_ub) or (None, None)."""
    E, T, L, red, m = prob.E, prob.red.T, prob.L, prob.red, len(prob.E)
    n = len(X)
    A_ub = b_ub = None
    # members near the length floor: ℓ_e + ∇ℓ_e·δx >= floor_e (length is convex: its linearization from below
    # keeps the true length above the floor)
    near = np.flatnonzero(ell_x < prob.floor + 3.0 * r * L)  # a member changes by <= 2√2 r L
    if len(near):
        Dl = sp.csr_matrix((np.r_[t[near, 0], t[near, 1], -t[near, 0], -t[near, 1]],
                            (np.tile(np.arange(len(near)), 4),
                             np.r_[2 * E[near, 1], 2 * E[near, 1] + 1, 2 * E[near, 0], 2 * E[near, 0] + 1])),
                           shape=(len(near), 2 * n)) @ T * (r * L)
        A_ub = sp.hstack([sp.csr_matrix((len(near), 2 * m)), -Dl, Dl]).tocsr()
        b_ub = ell_x[near] - 1.01 * prob.floor[near]  # 1 % above the floor: HiGHS' tolerances
    if prob.folds is not None:
        A_ub, b_ub = _stack_rows(A_ub, b_ub, *_fold_rows(prob.folds, X, T, r * L), m)
    if prob.domain is not None:
        # inside the closed polygon, linearized (a vertex moves <= √2 r L; a member's quadratic remainder
        # |δd × δu| <= 4 (r L)²)
        Gd, hd = domain_rows(X, E, red.free, prob.domain.Pd, 3.0 * r * L, margin=4.0 * (r * L) ** 2,
                             member_movable=~prob.fixed)
        if Gd.shape[0]:
            A_ub, b_ub = _stack_rows(A_ub, b_ub, Gd @ T * (r * L), hd, m)
    return A_ub, b_ub


def _propose_slp(prob: _GeometryProblem, X: np.ndarray, f: np.ndarray, r: float):
    """The step LP of sequential linear programming: the joint problem linearized at (x, f) in (f', δx) inside
    the trust region |δy|_∞ <= r L (see :func:`optimize_truss_geometry`). Returns (δx (n,2), predicted V without
    the move cost), None if the LP fails."""
    E, T, L, p_scale, k, m = prob.E, prob.red.T, prob.L, prob.p_scale, prob.red.k, len(prob.E)
    n = len(X)
    B, ell_x = equilibrium_operator(X, E)
    d = X[E[:, 1]] - X[E[:, 0]]
    t = d / ell_x[:, None]
    gl = np.zeros((n, 2))  # ∇_x Σ|f_e| ℓ_e at fixed f
    np.add.at(gl, E[:, 1], np.abs(f)[:, None] * t)
    np.add.at(gl, E[:, 0], -np.abs(f)[:, None] * t)
    GT = geometric_stiffness(X, E, f) @ T
    # scaled: f' = p_scale * (u - w), δy = r L z with |z| <= 1; objective in units p_scale * L
    # δy = r L (z⁺ - z⁻), 0 <= z± <= 1, with a small cost ``move_cost`` p_scale |δy| so that vertices
    # whose move does not pay stay where they are (the LP would leave them anywhere in the box)
    Gs = GT * (r * L / p_scale)
    A = sp.hstack([B, -B, Gs, -Gs]).tocsr()
    cg = (T.T @ gl.ravel()) * (r / p_scale)
    c = np.r_[ell_x / L, ell_x / L, cg + prob.move_cost * r, -cg + prob.move_cost * r]
    A_ub, b_ub = _step_inequalities(prob, X, t, ell_x, r)
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A, b_eq=-prob.p / p_scale, bounds=_step_bounds(prob, X, r),
                  method="highs")
    if res.status != 0:
        return None
    z = res.x[2 * m:2 * m + k] - res.x[2 * m + k:]
    pred = float(res.fun - prob.move_cost * r * np.abs(res.x[2 * m:]).sum()) * p_scale * L
    return (T @ (z * (r * L))).reshape(n, 2), pred


def _trust_region(prob: _GeometryProblem, X: np.ndarray, state: tuple, hist: dict, iterations: int,
                  move_limit: float, tol: float):
    """The trust-region iterations of :func:`optimize_truss_geometry` from X and its LP ``state`` (f, V, λ):
    propose, place, check, solve the LP at the trial, accept if V decreases, adapt the radius, stop (see its
    stopping rule). Records into ``hist``; returns the last accepted (X, f) (not polished)."""
    f, vol, lam = state
    radius = move_limit
    for _ in range(iterations):
        if radius <= 1e-4 * move_limit:
            hist["converged"], hist["stopped"] = True, "radius"
            break
        hist["n_proposals"] += 1
        if prob.method == "gradient":
            prop = _propose_gradient(prob, X, f, lam, vol, radius)
        else:
            prop = _propose_slp(prob, X, f, radius)
        if prop is None:
            radius *= 0.5
            continue
        if prop[1] >= vol * (1 - 1e-3 * tol):  # no predicted decrease: a stationary point of the model
            hist["converged"], hist["stopped"] = True, "stationary"
            break
        dx, pred = prop
        Y = _place(prob, X, dx)
        why = _admissible(prob, Y)
        if why is not None:
            hist["n_rejected_geometry"] += 1
            hist[f"n_rejected_{why}"] += 1
            radius *= 0.5
            continue
        trial = _lp_or_none(Y, prob.E, prob.p, polish=False)
        hist["n_lp"] += 1
        if trial is None or trial[1] >= vol:
            hist["n_rejected_volume"] += 1
            radius *= 0.5
            continue
        rho = (vol - trial[1]) / (vol - pred)
        X, (f, vol, lam, _) = Y, trial
        radius = min(2.0 * radius, move_limit) if rho > 0.75 else (0.5 * radius if rho < 0.25 else radius)
        hist["volume"].append(vol)
        hist["radius"].append(radius)
        v = hist["volume"]
        if len(v) > 10 and v[-11] - v[-1] < tol * v[-1]:
            hist["converged"], hist["stopped"] = True, "stalled"
            break
    hist["radius_final"] = radius
    return X, f


def add_near_members(X: np.ndarray, edges: np.ndarray, f: np.ndarray, volume: float, loads: np.ndarray,
                     radius: float, polygon: np.ndarray | None = None):
    """A local ground structure at fixed nodes: every pair of vertices used by ``edges`` closer than
    ``radius`` (m; cKDTree) that is not a member yet, lies in the closed ``polygon`` (if given) and has a
    length > 0, offered to the least-volume LP together with the members. Returns (edges, f, Σ|f|ℓ,
    number of new members carrying force); the input unchanged if the LP does not improve."""
    from scipy.spatial import cKDTree

    X = np.asarray(X, dtype=np.float64)[:, :2]
    E = np.asarray(edges, dtype=np.int64)
    used = np.unique(E.ravel())
    pairs = used[cKDTree(X[used]).query_pairs(radius, output_type="ndarray")].reshape(-1, 2)
    pairs = np.sort(pairs, axis=1)
    if len(pairs):
        known = np.sort(E, axis=1)
        code = lambda a: a[:, 0] * (len(X) + 1) + a[:, 1]  # noqa: E731 - pair -> one integer
        pairs = pairs[~np.isin(code(pairs), code(known))]
    if len(pairs):
        ell = np.linalg.norm(X[pairs[:, 1]] - X[pairs[:, 0]], axis=1)
        pairs = pairs[ell > 1e-6 * radius]
    if polygon is not None and len(pairs):
        pairs = pairs[members_inside(X, pairs, polygon)]
    if not len(pairs):
        return E, f, volume, 0
    E2 = np.r_[E, pairs]
    try:
        f2, v2, _ = min_volume_forces(X, E2, loads)
    except ValueError:
        return E, f, volume, 0
    if v2 >= volume:
        return E, f, volume, 0
    n_new = int(np.sum(np.abs(f2[len(E):]) > 1e-9 * np.abs(f2).max(initial=1e-300)))
    return E2, f2, v2, n_new


def add_members_by_duals(X: np.ndarray, edges: np.ndarray, f: np.ndarray, volume: float, loads: np.ndarray,
                         polygon: np.ndarray | None = None, tol: float = 1e-3, max_rounds: int = 30,
                         max_pairs: int = 3_000_000, stall_rtol: float = 1e-7
                         ) -> tuple[np.ndarray, np.ndarray, float, dict]:
    """The ground structure on the truss's own nodes: the least Σ|f|ℓ over ``edges`` plus every pair of the
    vertices they use whose segment lies in the closed ``polygon``, by adding members where the LP's dual
    bound is violated. The duals λ of B f = -p (:func:`_lp`) are a virtual displacement with
    |t_e·(λ_i - λ_j)| <= ℓ_e on every member offered; a pair (i, j) not yet offered with virtual strain
    |(x_j - x_i)·(λ_i - λ_j)| / ℓ² > 1 + ``tol`` would lower Σ|f|ℓ if added (its reduced cost is negative). Each
    round adds the most violated pairs that lie in the polygon (at most max(2000, members offered)) and
    solves again; it stops when no pair inside violates the bound ("converged": the optimum over all
    pairs, within the factor 1 + tol of the dual bound), when two rounds in a row lower Σ|f|ℓ by less than
    ``stall_rtol`` (relative; "stalled": the degenerate LP's duals move without changing the optimum), or
    after ``max_rounds``. With more than ``max_pairs`` vertex pairs only the nearest pairs (cKDTree) are
    candidates. Returns (edges, f, Σ|f|ℓ, info: rounds, n_offered, n_candidate_pairs, stopped); the input
    unchanged if no pair lowers Σ|f|ℓ."""
    from scipy.spatial import cKDTree

    X = np.asarray(X, dtype=np.float64)[:, :2]
    E = np.asarray(edges, dtype=np.int64)
    p = np.asarray(loads, dtype=np.float64)[:, :2].ravel()
    n = len(X)
    used = np.unique(E.ravel())
    nu = len(used)
    if nu * (nu - 1) // 2 <= max_pairs:
        I, J = np.triu_indices(nu, 1)
        I, J = used[I], used[J]
    else:  # the nearest pairs only: a radius that gives about max_pairs of them
        span = float(np.hypot(*np.ptp(X[used], axis=0)))
        pr = used[cKDTree(X[used]).query_pairs(span * np.sqrt(2.0 * max_pairs / nu ** 2), output_type="ndarray")]
        I, J = pr[:, 0], pr[:, 1]
    d = X[J] - X[I]
    L2 = np.einsum("ij,ij->i", d, d)
    ell0 = np.linalg.norm(X[E[:, 1]] - X[E[:, 0]], axis=1)
    keep = L2 > (1e-6 * float(ell0.mean())) ** 2  # no member between coincident vertices
    I, J, d, L2 = I[keep], J[keep], d[keep], L2[keep]
    code = lambda a, b: np.minimum(a, b) * (n + 1) + np.maximum(a, b)  # noqa: E731 - pair -> one integer
    offered = np.isin(code(I, J), code(E[:, 0], E[:, 1]))
    checked, inside = offered.copy(), offered.copy()
    info = {"rounds": 0, "n_offered": len(E), "n_candidate_pairs": int(len(I)), "stopped": "rounds"}
    E_cur, best = E, (E, f, volume)
    small = 0
    while info["rounds"] < max_rounds:
        sol = _lp_or_none(X, E_cur, p, polish=False)
        info["rounds"] += 1
        if sol is None:
            break
        f_cur, v_cur, lam, _ = sol
        if v_cur < best[2]:
            small = small + 1 if best[2] - v_cur < stall_rtol * v_cur else 0
            best = (E_cur, f_cur, v_cur)
        else:
            small += 1
        if small >= 2:
            info["stopped"] = "stalled"
            break
        eps = np.abs(np.einsum("ij,ij->i", lam[I] - lam[J], d)) / L2
        cand = np.flatnonzero((eps > 1.0 + tol) & ~offered)
        new = cand[~checked[cand]]
        if len(new):
            checked[new] = True
            inside[new] = members_inside(X, np.c_[I[new], J[new]], polygon) if polygon is not None else True
        cand = cand[inside[cand]]
        if not len(cand):
            info["stopped"] = "converged"
            break
        take = cand[np.argsort(-eps[cand])[:max(2000, len(E_cur))]]
        offered[take] = True
        E_cur = np.r_[E_cur, np.c_[I[take], J[take]]]
    info["n_offered"] = len(E_cur)
    E_b, f_b, v_b = best
    if E_b is E:
        return E, f, volume, info
    B, ell = equilibrium_operator(X, E_b)
    f_b = _polish(B, f_b, p)
    v_b = float(np.sum(np.abs(f_b) * ell))
    if v_b >= volume:
        return E, f, volume, info
    return E_b, f_b, v_b, info


def _recent_gain(volume: list) -> float:
    """Relative decrease of the volume over the last 10 accepted steps (or all of them)."""
    v = np.asarray(volume, dtype=np.float64)
    return float((v[max(0, len(v) - 11)] - v[-1]) / max(abs(v[-1]), 1e-300))


def _net_boundary(face_vertices, face_offsets, n, with_edges=False):
    """(n,) bool: vertices on a face edge that belongs to one face only (and the unique face edges)."""
    fv, fo = np.asarray(face_vertices, np.int64), np.asarray(face_offsets, np.int64)
    sizes = np.diff(fo)
    face = np.repeat(np.arange(len(sizes)), sizes)
    nxt = fv[fo[face] + (np.arange(len(fv)) - fo[face] + 1) % sizes[face]]
    uniq, count = np.unique(np.sort(np.c_[fv, nxt], axis=1), axis=0, return_counts=True)
    bnd = np.zeros(n, bool)
    bnd[uniq[count == 1].ravel()] = True
    return (bnd, uniq) if with_edges else bnd


def boundary_glide(V2: np.ndarray, face_vertices: np.ndarray, face_offsets: np.ndarray, polygon: np.ndarray,
                   tol: float = 1e-3, return_corner_vertex: bool = False):
    """Where the boundary vertices of a polygon net may move: (corner (n,) bool — the vertex nearest to each
    polygon vertex, fixed; glide_edge (n,) int64 — the polygon edge k (polygon[k] -> polygon[k+1]) a
    boundary vertex lies on, within ``tol`` × the mean edge length, -1 for interior vertices and for
    boundary vertices on no polygon edge, which are then to be fixed too). With ``return_corner_vertex``
    also the vertex of each polygon corner, (k,) int64."""
    X = np.asarray(V2, dtype=np.float64)[:, :2]
    bnd, uniq = _net_boundary(face_vertices, face_offsets, len(X), with_edges=True)
    L = float(np.linalg.norm(X[uniq[:, 1]] - X[uniq[:, 0]], axis=1).mean())
    P = np.asarray(polygon, dtype=np.float64)[:, :2]
    a, b = P, np.roll(P, -1, axis=0)
    bi = np.flatnonzero(bnd)
    ab = b - a
    s = np.clip(np.einsum("vkc,kc->vk", X[bi, None] - a[None], ab) / np.sum(ab * ab, axis=1), 0.0, 1.0)
    dist = np.linalg.norm(X[bi, None] - (a[None] + s[..., None] * ab[None]), axis=2)
    k = np.argmin(dist, axis=1)
    glide = np.full(len(X), -1, np.int64)
    ok = dist[np.arange(len(bi)), k] < tol * L
    glide[bi[ok]] = k[ok]
    corner = np.zeros(len(X), bool)
    cv = bi[np.argmin(np.linalg.norm(X[bi, None] - P[None], axis=2), axis=0)]
    corner[cv] = True
    corner[bi[~ok]] = True
    return (corner, glide, cv) if return_corner_vertex else (corner, glide)


def inside_tolerance(polygon: np.ndarray) -> float:
    """The distance (m) by which a member may leave the closed polygon and still count as inside: 1e-11 x
    the polygon's span (rounding of coordinates on its edges; <= 1e-9 m for spans up to 100 m)."""
    P = np.asarray(polygon, dtype=np.float64)[:, :2]
    return 1e-11 * max(float(np.ptp(P, axis=0).max()), 1e-300)


def members_inside(V2: np.ndarray, edges: np.ndarray, polygon: np.ndarray, tol: float | None = None) -> np.ndarray:
    """(m,) bool: does member e lie in the closed polygon (shapely ``covers`` of the polygon grown by ``tol``
    m, default :func:`inside_tolerance`; vectorized over the members)?"""
    import shapely

    P = np.asarray(polygon, dtype=np.float64)[:, :2]
    X = np.asarray(V2, dtype=np.float64)[:, :2]
    E = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if not len(E):
        return np.zeros(0, bool)
    tol = inside_tolerance(P) if tol is None else float(tol)
    dom = shapely.Polygon(P).buffer(tol, join_style="mitre", mitre_limit=10.0)
    shapely.prepare(dom)
    return shapely.covers(dom, shapely.linestrings(np.stack([X[E[:, 0]], X[E[:, 1]]], axis=1)))


def max_outside_distance(V2: np.ndarray, edges: np.ndarray, polygon: np.ndarray) -> float:
    """The largest distance (m) of a point of a member from the closed polygon: 0 if every member lies in
    it. The parts outside (shapely ``difference``) are sampled at 1e-4 x the polygon's perimeter and at
    their end points (a measurement for reports and tests, not a constraint)."""
    import shapely

    P = np.asarray(polygon, dtype=np.float64)[:, :2]
    X = np.asarray(V2, dtype=np.float64)[:, :2]
    E = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    poly = shapely.Polygon(P)
    out = shapely.difference(shapely.linestrings(np.stack([X[E[:, 0]], X[E[:, 1]]], axis=1)), poly)
    out = out[~shapely.is_empty(out)]
    if not len(out):
        return 0.0
    pts = shapely.get_coordinates(shapely.segmentize(out, 1e-4 * poly.length))
    return float(shapely.distance(poly, shapely.points(pts)).max(initial=0.0))


def snap_to_polygon(V2: np.ndarray, polygon: np.ndarray, corner_vertex: np.ndarray, glide_edge: np.ndarray,
                    tol: float | None = None) -> tuple[np.ndarray, float]:
    """Put the net back on the polygon exactly: the vertex of each polygon corner (``corner_vertex`` (k,),
    -1 for none) onto the corner, every gliding vertex (``glide_edge`` (n,), polygon edge or -1) onto its
    edge (clamped to its ends), and any other vertex outside the closed polygon onto its nearest boundary
    point. The upstream steps hold these only up to their tolerances (Planarize's corners are a weighted
    constraint: ~1e-3 m off when it does not converge), and a load 1 mm off its corner has a moment the
    other loads do not balance. Returns (V2 (n,2), largest move in m)."""
    import shapely

    P = np.asarray(polygon, dtype=np.float64)[:, :2]
    X = np.array(V2, dtype=np.float64)[:, :2]
    X0 = X.copy()
    ge = np.asarray(glide_edge, dtype=np.int64)
    g = np.flatnonzero(ge >= 0)
    if len(g):
        a, b = P[ge[g]], P[(ge[g] + 1) % len(P)]
        ab = b - a
        t = np.clip(np.sum((X[g] - a) * ab, axis=1) / np.sum(ab * ab, axis=1), 0.0, 1.0)
        X[g] = a + t[:, None] * ab
    cv = np.asarray(corner_vertex, dtype=np.int64)
    X[cv[cv >= 0]] = P[cv >= 0]
    tol = inside_tolerance(P) if tol is None else float(tol)
    poly = shapely.Polygon(P)
    pts = shapely.points(X)
    out = ~shapely.covers(poly.buffer(tol, join_style="mitre", mitre_limit=10.0), pts)
    if np.any(out):
        ring = poly.exterior
        X[out] = shapely.get_coordinates(shapely.line_interpolate_point(ring,
                                                                        shapely.line_locate_point(ring, pts[out])))
    return X, float(np.linalg.norm(X - X0, axis=1).max(initial=0.0))


def weld_coincident_nodes(X: np.ndarray, edges: np.ndarray, axial: np.ndarray, loads: np.ndarray,
                          tol: float, return_rep: bool = False):
    """Join truss nodes that lie within ``tol`` (m) of each other into one joint: their members and loads
    move to the group's lowest-index vertex (the others stay in the vertex list without members or load),
    members that became one pair are one member with the sum of the forces, and members of zero length go.
    Nodal equilibrium is kept exactly: the merged node's residual is the sum of the group's residuals, at
    the same point. Two nodes at one point, each with its own members (left by snapping vertices onto a
    polygon corner), are two joints that cannot be built. Returns ``(edges, axial, loads, n_welded)``, with
    ``return_rep`` also ``rep`` (n,), the joint's vertex of every vertex."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(X).query_pairs(tol, output_type="ndarray")
    if len(pairs) == 0:
        return (edges, axial, loads, 0) + ((np.arange(len(X)),) if return_rep else ())
    n = len(X)
    _, label = connected_components(coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)),
                                    directed=False)
    rep = np.full(label.max() + 1, n, np.int64)
    np.minimum.at(rep, label, np.arange(n))
    rep = rep[label]  # (n,) the lowest index of each vertex's group
    loads = np.array(loads, dtype=np.float64)
    moved = rep != np.arange(n)
    np.add.at(loads, rep[moved], loads[moved])
    loads[moved] = 0.0
    E = rep[edges]
    live = E[:, 0] != E[:, 1]
    E, f = E[live], np.asarray(axial, np.float64)[live]
    # one member per pair (orientation kept from the first: a force is the same either way)
    key = np.sort(E, axis=1)
    uniq, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    f_sum = np.zeros(len(uniq))
    np.add.at(f_sum, inv.ravel(), f)
    return (E[first], f_sum, loads, int(moved.sum())) + ((rep,) if return_rep else ())


def merge_coincident_vertices(V2: np.ndarray, edges: np.ndarray, face_vertices: np.ndarray, face_offsets: np.ndarray,
                              keep_first: np.ndarray | None = None, tol: float = 1e-6):
    """Collapse the members shorter than ``tol`` × the mean member length (coincident vertices left by the
    extraction: their direction is numerical noise, and a member of zero length cannot be optimized).

    Each group of vertices joined by such members is represented by one of them (a vertex of
    ``keep_first`` (n,) bool if the group has one, else the lowest index); the others stay in the vertex
    list without members. Returns (rep (n,) int64 representative of every vertex, edges (m',2) without
    the collapsed members and duplicates, face_vertices, face_offsets with repeated corners removed and
    faces of fewer than 3 corners dropped, kept_faces (nf',) int64 indices of the kept faces)."""
    X = np.asarray(V2, dtype=np.float64)[:, :2]
    E = np.asarray(edges, dtype=np.int64)
    fv, fo = np.asarray(face_vertices, np.int64), np.asarray(face_offsets, np.int64)
    n = len(X)
    ell = np.linalg.norm(X[E[:, 1]] - X[E[:, 0]], axis=1)
    short = ell < tol * ell.mean()
    rep = np.arange(n)
    if not np.any(short):
        return rep, E, fv, fo, np.arange(len(fo) - 1)
    from scipy.sparse.csgraph import connected_components

    S = E[short]
    _, comp = connected_components(sp.csr_matrix((np.ones(len(S)), (S[:, 0], S[:, 1])), shape=(n, n)), directed=False)
    pri = np.zeros(n) if keep_first is None else (~np.asarray(keep_first, bool)).astype(float)
    order = np.lexsort((np.arange(n), pri, comp))  # by component, preferred vertices first, then index
    first = np.r_[True, comp[order][1:] != comp[order][:-1]]
    head = np.maximum.accumulate(np.where(first, np.arange(n), 0))
    rep[order] = order[head]
    E2 = rep[E]
    E2 = E2[E2[:, 0] != E2[:, 1]]
    E2 = np.unique(np.sort(E2, axis=1), axis=0)
    sizes = np.diff(fo)
    face = np.repeat(np.arange(len(sizes)), sizes)
    r = rep[fv]
    nxt = r[fo[face] + (np.arange(len(fv)) - fo[face] + 1) % sizes[face]]
    keep = r != nxt
    new_sizes = np.bincount(face[keep], minlength=len(sizes))
    kept_faces = np.flatnonzero(new_sizes >= 3)
    keep &= np.isin(face, kept_faces)
    fv2 = r[keep]
    fo2 = np.r_[0, np.cumsum(new_sizes[kept_faces])]
    return rep, E2, fv2, fo2, kept_faces


def mechanism_report(V2: np.ndarray, edges: np.ndarray, loads: np.ndarray, rel_tol: float = 1e-8) -> dict:
    """Why a truss can or cannot carry its loads (dense SVD of B; for nets of up to a few thousand members).

    n_mechanisms: 2n - rank(B) - 3, the internal (non-rigid) mechanisms; n_self_stress: m - rank(B), the
    force states in equilibrium without load (the LP's freedom); load_work: |Πp| / |p| with Π the projection
    on the left null space of B (rigid motions and mechanisms): the loads can be balanced iff it is 0, and
    the LP's residual scales with it; min_singular_value: the smallest non-zero singular value of B."""
    B, _ = equilibrium_operator(V2, edges)
    p = np.asarray(loads, dtype=np.float64)[:, :2].ravel()
    U, S, _ = np.linalg.svd(B.toarray(), full_matrices=True)
    rank = int(np.sum(S > rel_tol * S.max()))
    left = U[:, rank:]
    return {"n_mechanisms": int(B.shape[0] - rank - 3), "n_self_stress": int(B.shape[1] - rank),
            "load_work": float(np.linalg.norm(left.T @ p) / max(np.linalg.norm(p), 1e-300)),
            "min_singular_value": float(S[rank - 1]) if rank else 0.0}


@dataclass(frozen=True)
class TrussLPOptions:
    """Settings of :func:`truss_lp` (the TrussLP node's parameters)."""

    add_cell_diagonals: bool = option(False, doc="also offer the diagonals of every face as members; the LP keeps "
                                                 "those it needs (a quad net alone is a mechanism: it carries the "
                                                 "loads only in the one geometry Planarize tuned, with no choice of "
                                                 "forces)")
    extra_members_radius: float = option(0.0, min=0.0, max=10.0, unit="1",
                                         doc="after the geometry optimization, also offer every pair of the truss's "
                                             "vertices closer than this times the mean member length whose segment "
                                             "lies in the polygon (a local ground structure at the optimized nodes); "
                                             "the LP keeps those it uses. 0: off")
    far_members: bool = option(True, doc="with extra_members_radius > 0: then also offer, by the LP's dual check "
                                         "(member adding), every farther pair of the truss's vertices inside the "
                                         "polygon that lowers sum |f| l: the ground structure on the truss's own nodes")
    optimize_geometry: bool = option(False, doc="also move the nodes to minimize sum |f| l (the paper's direct "
                                                "optimization of the truss; see optimize_truss_geometry). Off: forces "
                                                "only, at the input geometry")
    geometry_iterations: int = option(400, min=1, doc="budget of step proposals (one LP each, plus one LP per trial) "
                                                      "of the geometry optimization")
    move_limit: float = option(0.1, min=1e-6, max=1.0, unit="1",
                               doc="largest move of a vertex coordinate per step, in units of the mean member length")
    min_length_ratio: float = option(0.2, min=0.0, max=1.0, unit="1",
                                     doc="no member gets shorter than this times the mean member length (or half "
                                         "its start length if it is already shorter)")
    allowable_stress_pa: float = option(235e6, min=1.0, unit="Pa",
                                        doc="limit stress |sigma_min| = |sigma_max| for the volume sum |f| l / sigma")
    density_kg_per_m3: float = option(7850.0, min=0.0, unit="kg/m^3",
                                      doc="material density for the mass of the fully stressed truss")


class TrussInputError(ValueError):
    """A structure :func:`truss_lp` cannot work on: not planar, no faces for the geometry optimization, loads no
    member forces balance (the TrussLP node reports it on its ``structure`` input)."""


def _planar_truss(structure: dict):
    """(V (n,3), edges (m,2), loads (n,2) a copy, face_vertices, face_offsets, has_faces, Σ|f|ℓ of the input
    forces) of a planar structure."""
    V, E = np.asarray(structure["V"], np.float64), np.asarray(structure["edges"], np.int64)
    if np.abs(V[:, 2]).max(initial=0.0) > 1e-9 * max(1.0, float(np.ptp(V[:, :2]))):
        raise TrussInputError("TrussLP needs a planar truss (z = 0); got a structure with heights")
    loads = np.array(structure["vertex_load"], np.float64)[:, :2]
    fv, fo = structure.get("face_vertices"), structure.get("face_offsets")
    has_faces = fv is not None and fo is not None
    if has_faces:
        fv, fo = np.asarray(fv, np.int64), np.asarray(fo, np.int64)
    ell0 = np.linalg.norm(V[E[:, 1], :2] - V[E[:, 0], :2], axis=1)
    return V, E, loads, fv, fo, has_faces, float(np.sum(np.abs(structure["axial_force"]) * ell0))


def _polygon_pins(X: np.ndarray, loads: np.ndarray, polygon: np.ndarray, forces, fv, fo, has_faces: bool):
    """Which vertices sit on the polygon: (corner mask (n,), glide edge per vertex (n,) or -1, the vertex of each
    polygon corner (N,)). With faces the net's boundary vertices glide (:func:`boundary_glide`); without, each
    corner takes its nearest vertex. A loaded polygon corner's vertex is the vertex that carries its force
    (Planarize may have moved another vertex nearer to the corner)."""
    if has_faces:
        corner, glide, cv = boundary_glide(X, fv, fo, polygon, return_corner_vertex=True)
    else:
        corner, glide = np.zeros(len(X), bool), np.full(len(X), -1, np.int64)
        cv = np.argmin(np.linalg.norm(X[:, None] - polygon[None], axis=2), axis=0)
        corner[cv] = True
    li = np.flatnonzero(np.linalg.norm(loads, axis=1) > 0)
    Fk = np.asarray(np.zeros((len(polygon), 2)) if forces is None else forces, np.float64)[:, :2]
    if len(li) and len(Fk) == len(polygon):
        kk = np.flatnonzero(np.linalg.norm(Fk, axis=1) > 0)
        j = li[np.argmin(np.linalg.norm(X[li][None] - polygon[kk][:, None], axis=2), axis=1)]
        same = np.linalg.norm(loads[j] - Fk[kk], axis=1) <= 1e-9 * np.linalg.norm(Fk[kk], axis=1)
        corner[cv[kk[same]]] = False
        cv[kk[same]] = j[same]
        corner[cv] = True
        glide[cv] = -1
    return corner, glide, cv


def _snap_stage(X, loads, polygon, forces, fv, fo, has_faces: bool):
    """Corners, loads and gliding vertices exactly on the polygon, nothing outside it (:func:`_polygon_pins`,
    :func:`snap_to_polygon`). Returns (X, largest snap move (m), corner mask, glide edge per vertex)."""
    corner, glide, cv = _polygon_pins(X, loads, polygon, forces, fv, fo, has_faces)
    X, snap_move = snap_to_polygon(X, polygon, cv, glide)
    return X, snap_move, corner, glide


def _merge_stage(X, E, fv, fo, loads, corner, glide, structure: dict):
    """Before the geometry optimization: the fixed vertices (polygon corners, or without a polygon (``corner``
    None) the net's boundary, and the loaded vertices) and coincident vertices merged
    (:func:`merge_coincident_vertices`): a merged vertex's load and fixing go to its representative. Updates X
    and loads in place; returns (E, fv, fo, fixed mask, glide edge per vertex, n_merged, the structure's updated
    face arrays)."""
    if corner is None:
        corner, glide = _net_boundary(fv, fo, len(X)), np.full(len(X), -1, np.int64)
    fixed = corner | (np.linalg.norm(loads, axis=1) > 0)
    rep, E, fv, fo, kept = merge_coincident_vertices(X, E, fv, fo, keep_first=fixed)
    moved = rep != np.arange(len(X))
    n_merged = int(moved.sum())
    faces = {}
    if n_merged:
        np.add.at(loads, rep[moved], loads[moved])
        loads[moved] = 0.0
        X[moved] = X[rep[moved]]
        np.logical_or.at(fixed, rep[moved], fixed[moved])
        if "planarity" in structure and len(structure["planarity"]) == len(structure["face_offsets"]) - 1:
            faces["planarity"] = np.asarray(structure["planarity"])[kept]
        faces["face_vertices"], faces["face_offsets"] = fv, fo
    return E, fv, fo, fixed, glide, n_merged, faces


def _candidate_members(X, E, fv, fo, polygon, add_cell_diagonals: bool):
    """The members offered to the LP: the net's members in the closed polygon, then (``add_cell_diagonals``) the
    faces' diagonals of non-zero length in the polygon. Returns (edges, n_net, n_outside_net, n_outside_diag)."""
    n_outside_net = n_outside_diag = 0
    if polygon is not None:
        ins = members_inside(X, E, polygon)
        n_outside_net = int((~ins).sum())
        E = E[ins]
    n_net = len(E)
    if add_cell_diagonals:
        D = cell_diagonals(fv, fo, E)
        if len(D):  # no diagonal between coincident corners (left by Planarize or by the snap)
            lD = np.linalg.norm(X[D[:, 1]] - X[D[:, 0]], axis=1)
            D = D[lD > 1e-6 * np.linalg.norm(X[E[:, 1]] - X[E[:, 0]], axis=1).mean()]
        if polygon is not None and len(D):
            ins = members_inside(X, D, polygon)
            n_outside_diag = int((~ins).sum())
            D = D[ins]
        E = np.r_[E, D]
    return E, n_net, n_outside_net, n_outside_diag


def _forces_with_rescue(X, E, loads, polygon, add_cell_diagonals: bool, L_mean: float):
    """The least-volume forces on the candidate members (Equ. (1), :func:`min_volume_forces`). An upstream
    geometry put back on the polygon can leave a mechanism (vertices projected onto one boundary point or edge):
    then, with the diagonals offered, the near members inside the polygon (2.5 mean member lengths) brace it.
    Returns (edges, f, Σ|f|ℓ, n_bracing_members_offered)."""
    try:
        f, sum_fl, _ = min_volume_forces(X, E, loads)
        return E, f, sum_fl, 0
    except ValueError as e:
        E2 = E
        if polygon is not None and add_cell_diagonals:
            E2, f, sum_fl, _ = add_near_members(X, E, None, np.inf, loads, 2.5 * L_mean, polygon)
        if E2 is E:
            raise TrussInputError(str(e) + ("" if add_cell_diagonals else " (a quad net alone is a mechanism; try "
                                            "add_cell_diagonals)")) from None
        return E2, f, sum_fl, len(E2) - len(E)


def _geometry_stage(X, E, loads, fixed, polygon, glide, fv, fo, opts: TrussLPOptions, L_mean: float):
    """The paper's direct optimization of the node positions (:func:`optimize_truss_geometry`). Returns (X, f,
    Σ|f|ℓ, history, a warning or None when it stopped at its budget)."""
    try:
        X, f, hist = optimize_truss_geometry(X, E, loads, fixed, polygon=polygon, glide_edge=glide,
                                             face_vertices=fv, face_offsets=fo,
                                             iterations=int(opts.geometry_iterations),
                                             move_limit=float(opts.move_limit),
                                             min_length_ratio=float(opts.min_length_ratio), length_scale=L_mean)
    except ValueError as e:
        raise TrussInputError(f"geometry optimization: {e}") from None
    warning = None
    if not hist["converged"]:
        warning = (f"geometry optimization stopped at its budget of {int(opts.geometry_iterations)} step proposals "
                   f"without converging (last 10 accepted steps gained {_recent_gain(hist['volume']):.2e} of the "
                   "volume); raise geometry_iterations")
    return X, f, hist["volume"][-1], hist, warning


def _extra_members(starts: list, E, loads, polygon, radius: float, far_members: bool):
    """The members beyond the net's (:func:`add_near_members` within ``radius``, then with ``far_members``
    :func:`add_members_by_duals`) at each start geometry (name, X, f, Σ|f|ℓ): the optimized (or input) nodes and,
    with far members after the geometry optimization, also the start nodes (the geometry optimization moves the
    nodes for the net's topology: a ground structure at the start nodes can be lighter); the lighter truss is
    kept. Returns (name, X, edges, Σ|f|ℓ, f, dual-check info or None, number of extra members used)."""
    best = None
    for name, Xc, fc, vc in starts:
        Ec, fc, vc, _ = add_near_members(Xc, E, fc, vc, loads, radius, polygon)
        info = None
        if far_members:
            Ec, fc, vc, info = add_members_by_duals(Xc, Ec, fc, vc, loads, polygon)
        if best is None or vc < best[3]:
            best = (name, Xc, Ec, vc, fc, info)
    return (*best, int(np.sum(_used(best[4])[len(E):])))


def _used(f: np.ndarray) -> np.ndarray:
    """Members that carry a force (|f| above 1e-9 of the largest)."""
    return np.abs(f) > 1e-9 * np.abs(f).max(initial=1e-300)


def _weld_and_polish(X, E, f, loads, n_net: int, L_mean: float):
    """The final truss: the net's members and the other members the LP uses; nodes at one point (e.g. two
    vertices snapped onto one polygon corner) welded into one joint at its most loaded vertex (a polygon corner);
    forces that balance the loads to rounding on the final members (least-norm correction, :func:`_polish`).
    Returns (X, edges, f, loads, n_welded, B, ℓ)."""
    if len(E) > n_net:
        keep = _used(f)
        keep[:n_net] = True
        E, f = E[keep], f[keep]
    loads0 = loads.copy()
    E, f, loads, n_welded, rep = weld_coincident_nodes(X, E, f, loads, 1e-9 * max(L_mean, 1e-300), return_rep=True)
    if n_welded:
        X = X.copy()
        group = np.flatnonzero(np.isin(rep, rep[rep != np.arange(len(X))]))
        for r in np.unique(rep[group]):  # few joints
            g = group[rep[group] == r]
            X[g] = X[g[np.argmax(np.linalg.norm(loads0[g], axis=1))]]
    B, ell = equilibrium_operator(X, E)
    f = _polish(B, f, loads.ravel())
    return X, E, f, loads, n_welded, B, ell


def _truss_output(structure: dict, faces: dict, X, E, f, ell, loads, residual) -> dict:
    """The output structure: the input's fields, the merged faces, the final geometry, members and forces."""
    out = dict(structure)
    out.update(faces)
    out["V"] = np.c_[X, np.zeros(len(X))]
    out["edges"] = E
    out["axial_force"] = f
    out["force_density"] = f / ell
    out["vertex_load"] = np.c_[loads, np.zeros(len(X))]
    out["residual"] = residual
    # a 2D truss from boundary forces is self-equilibrated: no supports, no area load (kept if given)
    out.setdefault("supported", np.zeros(len(X), bool))
    out.setdefault("vertex_support", np.full(len(X), -1, np.int8))
    out.setdefault("planarity", np.zeros(len(out["face_offsets"]) - 1))
    out.setdefault("area_load_n_per_m2", 0.0)
    return out


def _truss_metrics(V, X, E, f, ell, loads, residual, volumes: dict, counts: dict, L_mean: float,
                   opts: TrussLPOptions) -> dict:
    """The node's metrics of the final truss: Σ|f|ℓ at each stage (``volumes``: before, fixed_geometry, final
    LP value, before_extra), volume and mass (Prop. 2: Σ|f|ℓ / σ), member counts, equilibrium residuals, node
    movements from the input ``V``."""
    sum_fl = volumes["final"]
    res_max = float(residual.max(initial=0.0))
    move = np.linalg.norm(X - V[:, :2], axis=1)
    return {
        "sum_abs_f_l_n_m": float(np.sum(np.abs(f) * ell)), "sum_abs_f_l_before_n_m": volumes["before"],
        "sum_abs_f_l_fixed_geometry_n_m": volumes["fixed_geometry"],
        "volume_m3": sum_fl / opts.allowable_stress_pa,
        "mass_kg": opts.density_kg_per_m3 * sum_fl / opts.allowable_stress_pa,
        "n_members": len(E), "n_welded_nodes": counts["n_welded"],
        "n_diagonals_used": int(len(E) - counts["n_net"]),
        "n_active_members": int(np.sum(_used(f))),
        "equilibrium_residual_max_n": res_max,
        "equilibrium_residual_rel_max": res_max / max(float(np.linalg.norm(loads, axis=1).sum()), 1e-300),
        "equilibrium_residual_rel_max_load": res_max / max(float(np.linalg.norm(loads, axis=1).max(initial=0.0)),
                                                           1e-300),
        "n_merged_vertices": counts["n_merged"],
        "n_extra_members_used": int(counts["n_extra"]), "n_bracing_members_offered": int(counts["n_rescue"]),
        "sum_abs_f_l_before_extra_n_m": float(volumes["before_extra"]),
        "mean_movement_rel": float(move.mean() / L_mean), "max_movement_rel": float(move.max() / L_mean),
    }


def _stage_metrics(polygon, X, E, snap_move: float, counts: dict, gs_geometry, gs_info, hist) -> dict:
    """The metrics of the optional stages: the polygon (snap, members left out, max distance outside), the far
    members' dual check, the geometry optimization."""
    metrics = {}
    if polygon is not None:
        metrics.update({"snap_to_polygon_max_m": snap_move, "n_net_members_outside": counts["n_outside_net"],
                        "n_diagonals_outside": counts["n_outside_diag"],
                        "max_outside_m": max_outside_distance(X, E, polygon)})
    if gs_info is not None:
        metrics.update({"far_members_geometry": gs_geometry,
                        "far_members_rounds": gs_info["rounds"], "far_members_stopped": gs_info["stopped"],
                        "far_members_offered": gs_info["n_offered"],
                        "far_members_candidate_pairs": gs_info["n_candidate_pairs"]})
    if hist is not None:
        metrics.update({
            "geometry_steps": len(hist["volume"]) - 1, "geometry_lp_solves": hist["n_lp"],
            "geometry_converged": bool(hist["converged"]),
            "geometry_rejected": hist["n_rejected_geometry"] + hist["n_rejected_volume"],
            "geometry_final_radius": float(hist["radius_final"]),
            "geometry_stopped": hist["stopped"], "geometry_proposals": hist["n_proposals"],
        })
    return metrics


def truss_lp(structure: dict, boundary: dict | None = None, opts: TrussLPOptions = TrussLPOptions(),
             warn: Callable[[str], None] | None = None) -> tuple[dict, dict, list[str]]:
    """The paper's final round of direct optimization of a 2D truss (section 2.3, step 4): the least-volume
    member forces (min Σ|f|ℓ subject to nodal equilibrium, Equ. (1), Prop. 2) on the structure's members and,
    with ``opts.optimize_geometry``, node positions (:func:`optimize_truss_geometry`).

    Stages: (1) with ``boundary`` (``polygon``, ``forces``), corners, loads and gliding vertices snapped onto the
    polygon; (2) with the geometry optimization, coincident vertices merged; (3) the candidate members (the net's
    and, with ``add_cell_diagonals``, the faces' diagonals, those in the polygon); (4) the force LP, a mechanism
    braced by near members; (5) the geometry optimization; (6) near and far extra members; (7) unused members
    dropped, coincident nodes welded, forces polished to equilibrium; (8) the metrics.

    Returns (output structure, metrics, warnings: members left out, results that stopped short); each warning
    also goes to ``warn`` as it arises. Raises :class:`TrussInputError` for a structure it cannot work on."""
    warnings: list[str] = []

    def _warn(msg: str) -> None:
        warnings.append(msg)
        if warn is not None:
            warn(msg)

    V, E, loads, fv, fo, has_faces, before = _planar_truss(structure)
    volumes, counts = {"before": before}, {"n_merged": 0}
    X = V[:, :2].copy()
    polygon = None if boundary is None else np.asarray(boundary["polygon"], np.float64)[:, :2]
    snap_move, faces, fixed, corner, glide = 0.0, {}, None, None, None
    if polygon is not None:
        X, snap_move, corner, glide = _snap_stage(X, loads, polygon, boundary.get("forces"), fv, fo, has_faces)
    if opts.optimize_geometry:
        if not has_faces:
            raise TrussInputError("optimize_geometry needs the faces of the net (face_vertices, face_offsets)")
        E, fv, fo, fixed, glide, counts["n_merged"], faces = _merge_stage(X, E, fv, fo, loads, corner, glide,
                                                                          structure)
    E, n_net, counts["n_outside_net"], counts["n_outside_diag"] = _candidate_members(X, E, fv, fo, polygon,
                                                                                     opts.add_cell_diagonals)
    if counts["n_outside_net"]:
        _warn(f"{counts['n_outside_net']} member(s) of the net leave the polygon and were left out")
    L_mean = float(np.linalg.norm(X[E[:n_net, 1]] - X[E[:n_net, 0]], axis=1).mean())
    E, f, sum_fl, counts["n_rescue"] = _forces_with_rescue(X, E, loads, polygon, opts.add_cell_diagonals, L_mean)
    volumes["fixed_geometry"] = sum_fl
    X_start, f_start, hist = X.copy(), f, None
    if opts.optimize_geometry:
        X, f, sum_fl, hist, warning = _geometry_stage(X, E, loads, fixed, polygon, glide, fv, fo, opts, L_mean)
        if warning:
            _warn(warning)
    volumes["before_extra"] = sum_fl
    counts["n_extra"], gs_geometry, gs_info = 0, None, None
    if opts.extra_members_radius > 0:
        starts = [("optimized" if hist is not None else "input", X, f, sum_fl)]
        if opts.far_members and hist is not None:
            starts.append(("start", X_start, f_start, volumes["fixed_geometry"]))
        gs_geometry, X, E, sum_fl, f, gs_info, counts["n_extra"] = _extra_members(
            starts, E, loads, polygon, float(opts.extra_members_radius) * L_mean, opts.far_members)
    volumes["final"] = sum_fl
    X, E, f, loads, counts["n_welded"], B, ell = _weld_and_polish(X, E, f, loads, n_net, L_mean)
    residual = np.linalg.norm((B @ f).reshape(-1, 2) + loads, axis=1)
    out = _truss_output(structure, faces, X, E, f, ell, loads, residual)
    metrics = _truss_metrics(V, X, E, f, ell, loads, residual, volumes, dict(counts, n_net=n_net), L_mean, opts)
    metrics.update(_stage_metrics(polygon, X, E, snap_move, counts, gs_geometry, gs_info, hist))
    return out, metrics, warnings


class TrussLP(Node):
    type_id = "TrussLP"
    version = 9
    doc = """The paper's final round of direct optimization of a 2D truss (section 2.3, step 4). On the fixed
    topology of the structure: the member forces that balance its vertex loads with the least sum |f| l
    (a linear program, HiGHS); with optimize_geometry also the node positions (sequential linear
    programming with a trust region; loaded vertices and polygon corners fixed, boundary vertices gliding
    along the polygon given on the boundary input). The volume of steel is sum |f| l / sigma (Prop. 2)."""
    inputs = {"structure": Input("Structure", "a planar truss with vertex loads (Planarize in truss2d mode)"),
              "boundary": Input("Boundary", "the polygon: its corners stay fixed and the net's boundary vertices "
                                            "glide along its edges (without it every boundary vertex is fixed)",
                                required=False)}
    outputs = {"structure": Output("Structure", "the truss with the least-volume member forces (and geometry)")}
    options = TrussLPOptions

    def run(self, ctx, structure, opts, boundary=None):
        try:
            out, metrics, _ = truss_lp(structure, boundary, opts, warn=ctx.warn)
        except TrussInputError as e:
            raise NodeError(str(e), input="structure") from None
        return {"structure": out}, metrics
