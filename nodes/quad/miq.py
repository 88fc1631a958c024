"""Mixed-integer quadrangulation (Bommes, Zimmer, Kobbelt 2009): a seamless, field-aligned
parametrization (u, v) of the lifted surface with integer seam translations and singularities
at integer points. The algorithm (no code taken from libigl's removed ``miq.cpp`` or CoMISo):

1. comb the per-face cross (``igl.comb_cross_field``), integer mismatch r per edge
   (``igl.cross_field_mismatch``: r counter-clockwise quarter turns from f's d1 to g's), cut graph
   through the singularities (``igl.cut_mesh_from_singularities``, boundary "seams" dropped), cut
   mesh (``igl.cut_mesh``): a disk whose corners carry (u, v).
2. energy, per face f of area A_f and stiffness w_f (h = 1 / edge_length):

       E = sum_f A_f w_f [ (grad u . d1 - h)^2 + (1 + alpha) (grad u . d2)^2
                           + (1 + alpha) (grad v . d1)^2 + (grad v . d2 - h)^2 ]

   i.e. |grad u - h d1|^2 + |grad v - h d2|^2 plus alpha times the cross terms, which lets the
   scale vary along each family (principal nets are orthogonal, not conformal).
3. seams: for a seam edge with mismatch r, each endpoint's corners satisfy
   (u, v)_g = M(r) (u, v)_f + t_e, M = [[c, s], [-s, c]], (c, s) = (cos, sin)(r pi / 2),
   t_e a translation; one corner (a singular one if any) is anchored at (0, 0).
4. greedy rounding: integer variables are the t_e and the (u, v) of one corner per singular
   vertex. After each KKT solve every variable within 1e-6 of an integer is fixed, plus the one
   item closest to an integer; a singular vertex is rounded as a pair, to the nearest lattice
   point not already taken by a nearby rounded singularity (so a close pair is not merged).
5. stiffening: if uv triangles are flipped, w_f += min(distortion_f, 5) with
   distortion = |s1 / h - 1| + |s2 / h - 1| (s1, s2 the singular values of the uv Jacobian), and
   the rounding is redone; the pass with fewest flips is kept.

The KKT system [[Q, C^T], [C, -eps I]] tolerates the redundant seam rows (t's along one seam
branch are equal). It is solved with SuperLU.
"""
from __future__ import annotations

import time

import igl
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["cut_and_seams", "seamless_parametrization", "uv_flips"]


def cut_and_seams(V, F, d1, d2):
    """Comb, mismatch, cut. Returns dict with P1c, P2c, mm, Vc, Fc, I (corner -> vertex), seam
    arrays (f, k, g, j, r) for interior seam edges, TT."""
    V = np.ascontiguousarray(V, float)
    F = np.ascontiguousarray(F, np.int64)
    P1c, P2c = igl.comb_cross_field(V, F, np.ascontiguousarray(d1, float), np.ascontiguousarray(d2, float))
    mm = igl.cross_field_mismatch(V, F, P1c, P2c, True)
    TT, TTi = igl.triangle_triangle_adjacency(F)
    seams = igl.cut_mesh_from_singularities(V, F, mm)
    seams = np.ascontiguousarray(seams & (TT >= 0))
    Vc, Fc, I = igl.cut_mesh(V, F, seams)
    f, k = np.nonzero(seams & (TT > np.arange(len(F))[:, None]))
    g, j = TT[f, k], TTi[f, k]
    r = np.mod(mm[f, k], 4)
    return {"P1c": P1c, "P2c": P2c, "mm": mm, "Vc": Vc, "Fc": Fc, "I": I, "TT": TT,
            "seam": (f, k, g, j, r), "n_seam_edges": len(f)}


def _operators(Vc, Fc, P1c, P2c):
    G = igl.grad(Vc, Fc).tocsr()
    nf = len(Fc)
    Gx, Gy, Gz = G[:nf], G[nf:2 * nf], G[2 * nf:]
    D1 = sp.diags(P1c[:, 0]) @ Gx + sp.diags(P1c[:, 1]) @ Gy + sp.diags(P1c[:, 2]) @ Gz
    D2 = sp.diags(P2c[:, 0]) @ Gx + sp.diags(P2c[:, 1]) @ Gy + sp.diags(P2c[:, 2]) @ Gz
    area = 0.5 * igl.doublearea(Vc, Fc)
    return D1.tocsr(), D2.tocsr(), area


def _constraints(cut, nc, anchor):
    """Seam rows C x = 0 over x = [u (nc), v (nc), t (2 ns)] plus the anchor rows."""
    f, k, g, j, r = cut["seam"]
    Fc = cut["Fc"]
    ns = len(f)
    c = np.rint(np.cos(r * np.pi / 2))
    s = np.rint(np.sin(r * np.pi / 2))
    # corners: edge k of f is (a, b); edge j of g is (b, a)
    pa, pb = Fc[f, k], Fc[f, (k + 1) % 3]
    qb, qa = Fc[g, j], Fc[g, (j + 1) % 3]
    rows, cols, vals = [], [], []
    row = 0
    tu = 2 * nc + 2 * np.arange(ns)
    tv = tu + 1
    for p, q in ((pa, qa), (pb, qb)):
        ru = row + 2 * np.arange(ns)
        rv = ru + 1
        # u_q - c u_p - s v_p - t_u = 0
        rows += [ru, ru, ru, ru]
        cols += [q, p, nc + p, tu]
        vals += [np.ones(ns), -c, -s, -np.ones(ns)]
        # v_q + s u_p - c v_p - t_v = 0
        rows += [rv, rv, rv, rv]
        cols += [nc + q, p, nc + p, tv]
        vals += [np.ones(ns), s, -c, -np.ones(ns)]
        row += 2 * ns
    rows += [np.array([row, row + 1])]
    cols += [np.array([anchor, nc + anchor])]
    vals += [np.ones(2)]
    row += 2
    C = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(row, 2 * nc + 2 * ns))
    return C


def uv_flips(Fc, uv):
    a, b, c = uv[Fc[:, 0]], uv[Fc[:, 1]], uv[Fc[:, 2]]
    ar = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    return ar <= 0, 0.5 * ar


def _singular_corners(V, I, nc: int, singular_vertices):
    """One corner of the cut mesh per singular vertex, and the anchor corner (the first singular one, else
    the corner of the vertex nearest the centroid). Returns ``(sing, sing_c, anchor)``."""
    first_corner = np.full(len(V), -1, np.int64)
    first_corner[I[::-1]] = np.arange(nc)[::-1]
    sing = np.asarray(singular_vertices, np.int64)
    sing_c = first_corner[sing] if len(sing) else np.zeros(0, np.int64)
    anchor = int(sing_c[0]) if len(sing_c) else int(first_corner[np.argmin(np.linalg.norm(V - V.mean(0), axis=1))])
    return sing, sing_c, anchor


def _boundary_isoline_rows(cut, nc: int, nx: int, boundary_align_deg: float):
    """Rows B x = 0 keeping v (u) constant along every boundary edge within ``boundary_align_deg`` of d1
    (of d2), and the variables that are to be integers with them. ``(None, [])`` when no edge qualifies."""
    Vc, Fc = cut["Vc"], cut["Fc"]
    bf, bk = np.nonzero(cut["TT"] < 0)
    pa, pb = Fc[bf, bk], Fc[bf, (bk + 1) % 3]
    e = Vc[pb] - Vc[pa]
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    c1 = np.abs(np.sum(e * cut["P1c"][bf], 1))
    c2 = np.abs(np.sum(e * cut["P2c"][bf], 1))
    ct = np.cos(np.radians(float(boundary_align_deg)))
    along1, along2 = c1 >= ct, (c2 >= ct) & ~(c1 >= ct)
    # along d1: v constant; along d2: u constant
    ia = np.r_[nc + pa[along1], pa[along2]]
    ib = np.r_[nc + pb[along1], pb[along2]]
    m = len(ia)
    if not m:
        return None, np.zeros(0, np.int64)
    B = sp.csr_matrix((np.r_[np.ones(m), -np.ones(m)], (np.r_[np.arange(m), np.arange(m)], np.r_[ia, ib])),
                      shape=(m, nx))
    return B, np.unique(np.r_[ia, ib])


def _energy_system(D1, D2, area, w, alpha: float, h: float, nc: int, ns: int):
    """Normal equations (Q, b) of the energy of step 2 (module doc) over x = [u, v, t]."""
    nf = len(area)
    sw = np.sqrt(area * w)
    Z = sp.csr_matrix((nf, nc))
    L = sp.vstack([sp.hstack([sp.diags(sw) @ D1, Z]),
                   sp.hstack([sp.diags(sw * np.sqrt(1 + alpha)) @ D2, Z]),
                   sp.hstack([Z, sp.diags(sw * np.sqrt(1 + alpha)) @ D1]),
                   sp.hstack([Z, sp.diags(sw) @ D2])]).tocsr()
    rhs = np.r_[sw * h, np.zeros(2 * nf), sw * h]
    Q = (L.T @ L).tocsr()
    b = L.T @ rhs
    Q = sp.block_diag([Q, sp.csr_matrix((2 * ns, 2 * ns))]).tocsr()
    return Q, np.r_[b, np.zeros(2 * ns)]


class _KKTSolver:
    """min 1/2 x^T Q x - b^T x subject to C x = 0 and x[fixed_idx] = fixed_val, by the regularized KKT
    system [[Q, C^T], [C, -eps I]] (SuperLU); counts the solves and their time."""

    def __init__(self, C, nx: int, eps: float):
        self.C, self.nx, self.eps = C, nx, eps
        self.n_solves = 0
        self.t_solve = 0.0

    def solve(self, Q, b, fixed_idx: list, fixed_val: list) -> np.ndarray:
        ts = time.perf_counter()
        nfix = len(fixed_idx)
        Cf = sp.csr_matrix((np.ones(nfix), (np.arange(nfix), np.array(fixed_idx, np.int64))),
                           shape=(nfix, self.nx))
        Ct = sp.vstack([self.C, Cf]).tocsr()
        m = Ct.shape[0]
        K = sp.bmat([[Q, Ct.T], [Ct, -self.eps * sp.identity(m)]], format="csc")
        rhs_k = np.r_[b, np.zeros(self.C.shape[0]), np.array(fixed_val, float)]
        x = spla.splu(K, permc_spec="COLAMD").solve(rhs_k)[:self.nx]
        self.n_solves += 1
        self.t_solve += time.perf_counter() - ts
        return x


def _nearest_singular_lattice_point(sing_open, sing_c, sing, x, nc: int, sing_taken, V, radius: float):
    """The open singular vertex closest to a lattice point not taken by a rounded singularity within
    ``radius`` (m), and that point: ``(index into sing, (u, v))``."""
    best_i, best_d, best_pt = None, np.inf, None
    for si in sing_open:
        cidx = sing_c[si]
        u, v = x[cidx], x[nc + cidx]
        for (cu, cv) in _lattice_candidates(u, v):
            if _taken(sing_taken, int(sing[si]), cu, cv, V, radius):
                continue
            dd = np.hypot(cu - u, cv - v)
            if dd < best_d:
                best_i, best_d, best_pt = si, dd, (cu, cv)
            break
    return best_i, best_pt


def _round_greedily(kkt: _KKTSolver, Q, b, x, int_t, t_open, sing_open, sing_c, sing, sing_taken, fixed_idx,
                    fixed_val, nc: int, V, edge_length: float, max_solves: int) -> np.ndarray:
    """Step 4 (module doc): fix every integer variable within 1e-6 of an integer plus one more item (the
    closest singular pair, else translation), re-solve, until all are integers. Extends ``fixed_idx`` /
    ``fixed_val`` and returns the last solution."""
    while True:
        if kkt.n_solves > max_solves:
            raise RuntimeError(f"MIQ rounding did not finish within {max_solves} solves")
        # batch: everything already (numerically) integer
        ti = int_t[t_open]
        dist = np.abs(x[ti] - np.rint(x[ti]))
        near = dist < 1e-6
        for idx in ti[near]:
            fixed_idx.append(int(idx))
            fixed_val.append(float(np.rint(x[idx])))
        t_open[np.searchsorted(int_t, ti[near])] = False
        ti = int_t[t_open]
        if not sing_open and len(ti) == 0:
            return x
        # one more item: the closest singular pair (preferred) or translation
        if sing_open:
            si, pt = _nearest_singular_lattice_point(sing_open, sing_c, sing, x, nc, sing_taken, V,
                                                     2.0 * edge_length)
            cidx = sing_c[si]
            fixed_idx += [int(cidx), int(nc + cidx)]
            fixed_val += [float(pt[0]), float(pt[1])]
            sing_taken.append((int(sing[si]), pt[0], pt[1]))
            sing_open.remove(si)
        elif len(ti):
            dist = np.abs(x[ti] - np.rint(x[ti]))
            i = int(np.argmin(dist))
            fixed_idx.append(int(ti[i]))
            fixed_val.append(float(np.rint(x[ti[i]])))
            t_open[np.searchsorted(int_t, ti[i])] = False
        x = kkt.solve(Q, b, fixed_idx, fixed_val)


def _stiffening(D1, D2, uv, h: float) -> np.ndarray:
    """Step 5 (module doc): the weight increment min(distortion_f, 5) per face."""
    gu1, gu2, gv1, gv2 = D1 @ uv[:, 0], D2 @ uv[:, 0], D1 @ uv[:, 1], D2 @ uv[:, 1]
    J = np.stack([np.c_[gu1, gu2], np.c_[gv1, gv2]], axis=1)
    sv = np.linalg.svd(J, compute_uv=False)
    dist = np.abs(sv[:, 0] / h - 1) + np.abs(sv[:, 1] / h - 1)
    return np.minimum(dist, 5.0)


def seamless_parametrization(V, F, d1, d2, edge_length, singular_vertices=(), alignment_weight=10.0,
                             stiffening_passes=10, eps=1e-10, max_solves=400, cut=None,
                             boundary_align_deg=None, reround=False):
    """Integer-seamless parametrization of (V, F) aligned with the cross (d1, d2) per face.

    edge_length (m): target quad edge length, h = 1 / edge_length. boundary_align_deg: if given,
    every boundary edge within this angle (deg) of d1 (of d2) keeps v (u) constant along it, and
    that constant is an integer, so the boundary becomes an isoline (boundary-aligned designs).
    reround: redo the greedy rounding in every stiffening pass (default: keep the integers of the
    first pass, one solve per pass).
    Returns a dict with the cut
    mesh (Vc, Fc, I), uv (nc, 2) per corner, flips, seam residual, solves and timings."""
    t0 = time.perf_counter()
    if cut is None:
        cut = cut_and_seams(V, F, d1, d2)
    Vc, Fc, I = cut["Vc"], cut["Fc"], cut["I"]
    nc = len(Vc)
    h = 1.0 / float(edge_length)
    D1, D2, area = _operators(Vc, Fc, cut["P1c"], cut["P2c"])
    sing, sing_c, anchor = _singular_corners(V, I, nc, singular_vertices)
    C = _constraints(cut, nc, anchor)
    ns = cut["n_seam_edges"]
    nx = 2 * nc + 2 * ns
    extra_int = np.zeros(0, np.int64)
    n_bnd_rows = 0
    if boundary_align_deg is not None:
        B, b_int = _boundary_isoline_rows(cut, nc, nx, boundary_align_deg)
        if B is not None:
            C = sp.vstack([B, C]).tocsr()  # keep the anchor rows last (the seam residual below skips them)
            extra_int, n_bnd_rows = b_int, B.shape[0]
    t_cut = time.perf_counter() - t0

    kkt = _KKTSolver(C, nx, eps)
    int_t = np.unique(np.r_[extra_int, np.arange(2 * nc, nx)])
    w = np.ones(len(Fc))
    best = None
    passes = []
    prev_fixed: tuple[list, list] = ([], [])
    for p in range(max(1, int(stiffening_passes) + 1)):
        Q, b = _energy_system(D1, D2, area, w, float(alignment_weight), h, nc, ns)
        fixed_idx: list[int] = []
        fixed_val: list[float] = []
        sing_open = list(range(len(sing_c)))
        sing_taken: list[tuple[int, float, float]] = []  # (vertex, u, v) of rounded singularities
        if len(sing_c):
            sing_open.remove(0)  # the anchor is at (0, 0)
            sing_taken.append((int(sing[0]), 0.0, 0.0))
        t_open = np.ones(len(int_t), bool)
        if p > 0 and not reround:
            fixed_idx += prev_fixed[0]
            fixed_val += prev_fixed[1]
            sing_open = []
            t_open[:] = False
        x = kkt.solve(Q, b, fixed_idx, fixed_val)
        x = _round_greedily(kkt, Q, b, x, int_t, t_open, sing_open, sing_c, sing, sing_taken, fixed_idx, fixed_val,
                            nc, V, edge_length, max_solves)
        prev_fixed = (list(fixed_idx), list(fixed_val))
        uv = np.c_[x[:nc], x[nc:2 * nc]]
        flipped, _ = uv_flips(Fc, uv)
        nflip = int(flipped.sum())
        passes.append(nflip)
        if best is None or nflip < best[0]:
            best = (nflip, uv.copy(), x.copy())
        if nflip == 0 or p == int(stiffening_passes):
            break
        if len(passes) >= 4 and min(passes[-3:]) >= min(passes[:-3]):
            break  # three passes without improvement
        w = w + _stiffening(D1, D2, uv, h)
    nflip, uv, x = best
    resid = float(np.abs(C[:-2] @ x).max()) if C.shape[0] > 2 else 0.0
    return {"Vc": Vc, "Fc": Fc, "I": I, "uv": uv, "flips": nflip, "flips_per_pass": passes,
            "seam_residual": resid, "n_solves": kkt.n_solves, "n_seam_edges": ns, "n_corners": nc,
            "time_cut_s": t_cut, "time_solve_s": kkt.t_solve, "time_total_s": time.perf_counter() - t0,
            "P1c": cut["P1c"], "P2c": cut["P2c"], "anchor": anchor, "n_boundary_rows": n_bnd_rows}


def _lattice_candidates(u, v):
    """Integer points around (u, v), nearest first."""
    cu, cv = np.floor(u), np.floor(v)
    pts = [(cu + i, cv + j) for i in (-1, 0, 1, 2) for j in (-1, 0, 1, 2)]
    pts.sort(key=lambda q: (q[0] - u) ** 2 + (q[1] - v) ** 2)
    return pts


def _taken(taken, vert, cu, cv, V, radius):
    for (w, tu, tv) in taken:
        if tu == cu and tv == cv and np.linalg.norm(V[w] - V[vert]) < radius:
            return True
    return False
