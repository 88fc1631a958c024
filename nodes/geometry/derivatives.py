"""Discrete derivative operators from weighted local polynomial fits (paper section 4.1, Equ. (14)).

For every vertex v of a planar triangulation, the Taylor relations

    f(w) - f(v) = Σ_{1 <= a+b <= d} D^{(a,b)} f(v) · dx^a dy^b / (a! b!),   (dx, dy) = w - v,

over the neighbours w in the k-ring of v form the over-determined system "M X = B" of the paper
(X: the derivatives at v, B: the differences of nodal values). The paper keeps X as variables with
the constraints Mᵀ M X = Mᵀ B; eliminating X gives X = (MᵀΩM)⁻¹ MᵀΩ B, a *linear operator* of the
nodal values. :func:`fit_operators` returns these operators as sparse (n x n) matrices, so a
derivative of a nodal field f is simply ``D["xx"] @ f``. The fit is exact for polynomials of the
fit degree (tested).

Weights Ω: ω_w = 1 / (1 + |w - v|² / h_v²) with h_v the RMS distance of the fit neighbours, so the
nearer neighbours count more. Boundary vertices get one-sided fits; wherever the k-ring has fewer
than 1.5 × (number of unknowns) neighbours or the scaled normal matrix is ill-conditioned
(cond > 1e8), the ring is enlarged for that vertex (up to k + 4).
"""
from __future__ import annotations

from math import factorial

import numpy as np
import scipy.sparse as sp

from .mesh import ring_matrix

__all__ = ["MONOMIALS", "fit_operators"]

MONOMIALS = {"x": (1, 0), "y": (0, 1), "xx": (2, 0), "xy": (1, 1), "yy": (0, 2),
             "xxx": (3, 0), "xxy": (2, 1), "xyy": (1, 2), "yyy": (0, 3)}


def _keys(degree: int) -> list[str]:
    return [k for k, (a, b) in MONOMIALS.items() if a + b <= degree]


def _fit_rows(V2, R, verts, keys, need, cond_max):
    """Fit at vertices ``verts`` using the rings in rows of ``R``. Returns (ok mask, rows, cols, vals)."""
    Rs = R[verts]
    cnt = np.diff(Rs.indptr) - 1  # minus the vertex itself
    K = max(int(cnt.max(initial=0)), 1)
    nv = len(verts)
    # neighbour table padded with the vertex itself (weight 0)
    nbr = np.repeat(verts[:, None], K, axis=1)
    rowid = np.repeat(np.arange(nv), np.diff(Rs.indptr))
    cols = Rs.indices
    keep = cols != verts[rowid]
    rowid, cols = rowid[keep], cols[keep]
    pos = np.arange(len(rowid)) - np.repeat(np.cumsum(np.r_[0, cnt[:-1]]), cnt)
    nbr[rowid, pos] = cols
    mask = np.zeros((nv, K), bool)
    mask[rowid, pos] = True
    d = V2[nbr] - V2[verts][:, None, :]
    h = np.sqrt((np.where(mask[..., None], d * d, 0.0).sum((1, 2))) / np.maximum(cnt, 1))
    h = np.where(h > 0, h, 1.0)
    ds = d / h[:, None, None]
    exps = [MONOMIALS[k] for k in keys]
    M = np.stack([ds[..., 0] ** a * ds[..., 1] ** b / (factorial(a) * factorial(b)) for a, b in exps], axis=-1)
    w = mask / (1.0 + (ds * ds).sum(-1))
    MtW = np.transpose(M * w[..., None], (0, 2, 1))  # (nv, p, K)
    Nm = MtW @ M  # (nv, p, p)
    ok = cnt >= need
    c = np.full(nv, np.inf)
    if ok.any():
        c[ok] = np.linalg.cond(Nm[ok])
    ok &= c < cond_max
    G = np.zeros_like(MtW)
    if ok.any():
        G[ok] = np.linalg.solve(Nm[ok], MtW[ok])
    scale = np.stack([h ** -(a + b) for a, b in exps], axis=-1)  # (nv, p)
    G *= scale[..., None]
    return ok, nbr, G


def fit_operators(V2: np.ndarray, F: np.ndarray, degree: int = 2, rings: int = 2,
                  cond_max: float = 1e8) -> dict[str, sp.csr_matrix]:
    """Derivative operators {"x","y","xx","xy","yy"} (degree 2) and also {"xxx","xxy","xyy","yyy"}
    (degree 3): (n x n) sparse matrices mapping nodal values to that derivative at every vertex,
    from a weighted least-squares Taylor fit over the ``rings``-ring (module docstring)."""
    V2 = np.asarray(V2, dtype=np.float64)[:, :2]
    F = np.asarray(F, dtype=np.int64)
    if degree not in (1, 2, 3):
        raise ValueError(f"degree must be 1, 2 or 3, got {degree}")
    n = len(V2)
    keys = _keys(degree)
    p = len(keys)
    need = int(np.ceil(1.5 * p))
    todo = np.arange(n)
    parts = []
    for k in range(rings, rings + 5):
        if todo.size == 0:
            break
        R = ring_matrix(F, k, n)
        ok, nbr, G = _fit_rows(V2, R, todo, keys, need, cond_max)
        if ok.any():
            parts.append((todo[ok], nbr[ok], G[ok]))
        todo = todo[~ok]
    if todo.size:
        raise ValueError(f"derivative fit under-determined at {todo.size} vertices (e.g. {todo[:5].tolist()}) "
                         f"even with {rings + 4}-rings; is the mesh connected and non-degenerate?")
    ops = {}
    for i, key in enumerate(keys):
        rows, cols, vals = [], [], []
        for verts, nbr, G in parts:
            g = G[:, i, :]  # (nv, K): coefficient of f(w) - f(v)
            rows += [np.repeat(verts, nbr.shape[1]), verts]
            cols += [nbr.ravel(), verts]
            vals += [g.ravel(), -g.sum(1)]
        ops[key] = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    return ops
