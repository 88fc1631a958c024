"""FormStressOptimize, 2D (plane) mode: the Airy potential of a volume-optimal truss-like continuum.

Problem (paper section 2.3 step 2, Prop. 4, section 4.2). Given the triangulated domain and the
AiryStrip (boundary values of φ from the loads), find φ minimizing

    T(φ) = ∫_D |κ₁| + |κ₂| dA  +  Σ_boundary edges ∫ |∂φ/∂n - ∂φʲ/∂n| ds,

κᵢ the eigenvalues of ∇²φ, which are the principal stresses σᵢ (Equ. (5); N/m, tension positive).
The second term counts the normal-derivative jump of φ against the strip along a boundary edge: it
is a boundary member carrying the force |jump| (Fig. 5c), cost |force| × length. With it, T is the
Michell volume measure Σ|f|ℓ of the continuum (× σ_allow = volume): for a principal net the
influence areas of the members of one family cover only half of the domain, so Equ. (6)'s
"2 Σ area_ij |curvature_ij|" tends to ∫|κ₁|+|κ₂| dA, *not* to 2∫ (tests/test_plane.py checks this on
a rectangle in uniform uniaxial tension, where Σ|f|ℓ = σ·W·H = ∫|σ₁|+|σ₂| dA by hand).

Discretization. φ is nodal; its values on boundary vertices are fixed to the strip's (the
tangential derivative then matches automatically). The Hessian and gradient at every vertex come
from the local-fit operators of :mod:`nodes.geometry.derivatives` (the eliminated form of the
paper's Equ. (14); degree 3 by default, which is exact on cubics). The area integral is the vertex
sum with A(v) = one third of the star area (Equ. (16)); the boundary integral is the trapezoid rule
over boundary mesh edges, with the normal derivative from the same fit at the boundary vertex.

Solvers:

* ``guided_projection`` (default): iteratively reweighted least squares, Equ. (15)/(16) with s = 0,
  run on :mod:`nodes.solver.gp`. Two formulations:
  - ``"eigen"`` (the paper's variables): X = (φ interior, λ₁, λ₂); constraints C5
    λ₁ + λ₂ = tr ∇²φ, λ₁λ₂ = det ∇²φ; energy Σ A (w₁λ₁² + w₂λ₂²) + Σ L w_j jump², weights
    w = 1/√(λ_{k-1}² + ε) rebuilt every iteration.
  - ``"nuclear"``: λ eliminated: Σᵢ wᵢλᵢ² with the previous eigenvectors is tr(H W H),
    W = (H_{k-1}² + ε I)^{-1/2}, so the energy rows are √A · (H W^{1/2}) (four per vertex) and
    the iteration is IRLS for the (smoothed) nuclear norm; it also penalizes a rotation of the
    principal frame, which the eigen form leaves free, and converges faster.
* ``convex`` (:mod:`nodes.formstress.convex`): |λ₁|+|λ₂| of a symmetric 2×2 matrix is its nuclear
  norm = max(|a+c|, ‖(a-c, 2b)‖), so the discretized problem is an SOCP (cvxpy + Clarabel); the true
  optimum of the same discretization.

Internally everything is non-dimensional: lengths by the span L, forces by F = max |f_i|, φ by F·L,
stresses by F/L.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..airy import J as JROT
from ..airy import strip_boundary_data
from ..geometry.derivatives import fit_operators
from ..geometry.mesh import vertex_areas
from ..solver import Constraint, Energy, NormalEquations, Variables, coo_jacobian, make_backend, solve

__all__ = [
    "PLANE_FORMULATIONS",
    "LocalQuadratic",
    "PlaneProblem",
    "build_plane_gp",
    "build_plane_problem",
    "plane_stress_field",
    "principal",
    "solve_plane_gp",
]

PLANE_FORMULATIONS = ("nuclear", "eigen")


@dataclass
class PlaneProblem:
    """Discretized 2D problem in non-dimensional units (see module docstring)."""

    n: int
    interior: np.ndarray        # (nI,) vertex ids of the unknowns
    bnd: np.ndarray             # (nB,) fixed vertex ids
    phi_b: np.ndarray           # (nB,) scaled boundary values
    Dxx: sp.csr_matrix          # (n, nI) operator on the unknowns
    Dxy: sp.csr_matrix
    Dyy: sp.csr_matrix
    hxx0: np.ndarray            # (n,) Hessian contribution of the fixed boundary values
    hxy0: np.ndarray
    hyy0: np.ndarray
    area: np.ndarray            # (n,) scaled vertex areas
    Jn: sp.csr_matrix           # (nj, nI) normal derivative at boundary incidences
    jn0: np.ndarray             # (nj,) constant part: fixed values' contribution minus strip normal derivative
    jlen: np.ndarray            # (nj,) scaled trapezoid lengths
    L: float                    # length scale (m)
    Fs: float                   # force scale (N)
    ops: dict                   # full (n, n) operators in scaled units
    origin: np.ndarray
    jumps_free: bool = True     # boundary members allowed (counted in the target); False: jumps held at 0

    def phi_full(self, u: np.ndarray) -> np.ndarray:
        phi = np.empty(self.n)
        phi[self.interior] = u
        phi[self.bnd] = self.phi_b
        return phi

    def hessian(self, u):
        return self.Dxx @ u + self.hxx0, self.Dxy @ u + self.hxy0, self.Dyy @ u + self.hyy0

    def jumps(self, u):
        return self.Jn @ u + self.jn0

    def target(self, u) -> float:
        """Scaled target T (multiply by Fs*L for N*m)."""
        a, b, c = self.hessian(u)
        nuc = np.maximum(np.abs(a + c), np.hypot(a - c, 2 * b))
        return float(self.area @ nuc + self.jlen @ np.abs(self.jumps(u)))

    def target_parts(self, u) -> dict:
        a, b, c = self.hessian(u)
        nuc = np.maximum(np.abs(a + c), np.hypot(a - c, 2 * b))
        s = self.Fs * self.L
        return {"area_term": float(self.area @ nuc) * s, "boundary_term": float(self.jlen @ np.abs(self.jumps(u))) * s}


def strip_scales(strip: dict) -> tuple[float, float, np.ndarray]:
    """Scales of a 2D problem from its AiryStrip: the length L (m, the polygon's bounding-box diagonal), the
    force Fs (N, the largest jump of the strip gradient = the largest load; 1 if unloaded) and the origin
    (the polygon's vertex mean). Unknowns are φ / (Fs L) at points (x - origin) / L."""
    P = np.asarray(strip["polygon"], dtype=np.float64)
    grad = np.asarray(strip["grad"], dtype=np.float64)
    L = float(np.hypot(*np.ptp(P, axis=0)))
    Fs = float(np.linalg.norm(np.diff(np.vstack([grad, grad[:1]]), axis=0), axis=1).max())
    return L, (Fs if Fs > 0 else 1.0), P.mean(axis=0)


def build_plane_problem(V2, F, boundary_vertex, vertex_edge, strip, *, fit_degree: int = 3, rings: int = 2,
                        boundary_jumps: bool = True) -> PlaneProblem:
    """Assemble the discretization (module docstring). V2 (n,2) m; vertex_edge: polygon edge of each
    boundary vertex (the edge a corner starts), as in the TriMesh record; strip: AiryStrip record."""
    V2 = np.asarray(V2, dtype=np.float64)[:, :2]
    F = np.asarray(F, dtype=np.int64)
    n = len(V2)
    P = np.asarray(strip["polygon"], dtype=np.float64)
    npoly = len(P)
    grad = np.asarray(strip["grad"], dtype=np.float64)
    L, Fs, origin = strip_scales(strip)
    bmask = np.asarray(boundary_vertex, dtype=bool)
    bnd = np.flatnonzero(bmask)
    interior = np.flatnonzero(~bmask)
    ve = np.asarray(vertex_edge, dtype=np.int64)
    if np.any(ve[bnd] < 0):
        raise ValueError("every boundary vertex needs its polygon edge (vertex_edge >= 0)")
    phi_b, _ = strip_boundary_data(strip, V2[bnd], ve[bnd])
    Xs = (V2 - origin) / L
    phi_b = phi_b / (Fs * L)
    # strip φ uses absolute coordinates; shifting the origin adds a linear function to φ (no stress),
    # but boundary values must stay consistent with the strip gradient used in the jump term, so the
    # values are taken in absolute coordinates (done above) and only scaled.
    try:
        ops = fit_operators(Xs, F, degree=fit_degree, rings=rings)
    except ValueError:
        # a sharp polygon corner (a spike of < ~25 deg) sees its rings only inside a narrow wedge: the
        # cubic fit's normal matrix there has a condition number of 1e8..1e10; accept up to 1e11
        ops = fit_operators(Xs, F, degree=fit_degree, rings=rings, cond_max=1e11)
    area = vertex_areas(Xs, F)

    def split(D):
        D = D.tocsc()
        return D[:, interior].tocsr(), D[:, bnd] @ phi_b

    Dxx, hxx0 = split(ops["xx"])
    Dxy, hxy0 = split(ops["xy"])
    Dyy, hyy0 = split(ops["yy"])
    # the jump rows: counted as boundary members, or (boundary_jumps False) held at zero
    from ..geometry.mesh import boundary_edges

    be = boundary_edges(F)  # ccw directed, interior on the left
    a, b = be[:, 0], be[:, 1]
    # the polygon edge of a boundary mesh edge: a corner "starts" its edge, so the start vertex decides
    pe = ve[a]
    t = P[(pe + 1) % npoly] - P[pe]
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    nrm = -(t @ JROT.T)  # outward normal n = -J t
    elen = np.linalg.norm(Xs[b] - Xs[a], axis=1)
    inc_v = np.r_[a, b]
    inc_n = np.r_[nrm, nrm]
    inc_e = np.r_[pe, pe]
    jlen = np.r_[elen, elen] / 2.0
    Dx, Dy = ops["x"].tocsr(), ops["y"].tocsr()
    Jfull = sp.diags(inc_n[:, 0]) @ Dx[inc_v] + sp.diags(inc_n[:, 1]) @ Dy[inc_v]
    Jfull = Jfull.tocsc()
    Jn = Jfull[:, interior].tocsr()
    # strip normal derivative in scaled units: grad/Fs (φ/(Fs L) per x/L)
    jn0 = Jfull[:, bnd] @ phi_b - np.sum(inc_n * grad[inc_e], axis=1) / Fs
    return PlaneProblem(n=n, interior=interior, bnd=bnd, phi_b=phi_b, Dxx=Dxx, Dxy=Dxy, Dyy=Dyy, hxx0=hxx0,
                        hxy0=hxy0, hyy0=hyy0, area=area, Jn=Jn, jn0=jn0, jlen=jlen, L=L, Fs=Fs, ops=ops,
                        origin=origin, jumps_free=bool(boundary_jumps))


def _pad_rows(M: sp.csr_matrix):
    """Row-wise padded pattern of a CSR matrix: (cols (m,K), vals (m,K), mask (m,K))."""
    M = sp.csr_matrix(M)
    M.sort_indices()
    cnt = np.diff(M.indptr)
    m = M.shape[0]
    K = max(int(cnt.max(initial=0)), 1)
    rows = np.repeat(np.arange(m), cnt)
    pos = np.arange(M.nnz) - np.repeat(M.indptr[:-1], cnt)
    cols = np.zeros((m, K), dtype=np.int64)
    vals = np.zeros((m, K))
    mask = np.zeros((m, K), dtype=bool)
    cols[rows, pos] = M.indices
    vals[rows, pos] = M.data
    mask[rows, pos] = True
    return cols, vals, mask


class LocalQuadratic:
    """Fast assembly of the IRLS normal equations of the 2D target, with a fixed sparsity pattern.

    Energy  Σ_v A_v h_vᵀ Q_v h_v + Σ_k L_k w_k j_k²  with h_v = (a, b, c)_v = G_v u_{N(v)} + h0_v the
    Hessian at vertex v (its fit touches only the neighbours N(v)) and j_k = g_k u + jn0_k the boundary
    jumps. The matrix Σ G_vᵀ (A_v Q_v) G_v + Σ L w g gᵀ is scattered into a CSR pattern computed once
    (only its upper triangle is computed; the lower half is a gather of it).

    Q_v = Σ_t C_vt B_t in a basis B_t of symmetric 3×3 matrices (``basis``: the six unit matrices by
    default; "trace" for the IRLS form tr(H W H) of Equ. (15), whose Q has only three free entries). The
    matrix entries and the right-hand side are linear in the coefficients C (and in the jump weights):
    when that map has at most ``map_max_nnz`` entries it is built once as a sparse matrix (``self.map``),
    and an assembly is one sparse matrix-vector product. Measured on the 1502-unknown systems of
    bench/fig14.py, inside the solver loop (caches cold after each factorization): 5.4 ms with the block
    products, 3.8 ms with the six-entry map (1.8 M entries, 22 MB), 1.7 ms with the trace map (0.9 M).
    Larger problems keep the block products.
    """

    # the six unit symmetric matrices, and the basis of tr(H W H) = hᵀ Q h with h = (a, b, c),
    # H = [[a, b], [b, c]], W = [[w00, w01], [w01, w11]]: Q = w00 B0 + w11 B1 + w01 B2
    BASIS_GENERAL = np.array([[[1, 0, 0], [0, 0, 0], [0, 0, 0]], [[0, 1, 0], [1, 0, 0], [0, 0, 0]],
                              [[0, 0, 1], [0, 0, 0], [1, 0, 0]], [[0, 0, 0], [0, 1, 0], [0, 0, 0]],
                              [[0, 0, 0], [0, 0, 1], [0, 1, 0]], [[0, 0, 0], [0, 0, 0], [0, 0, 1]]], float)
    BASIS_TRACE = np.array([[[1, 0, 0], [0, 1, 0], [0, 0, 0]], [[0, 0, 0], [0, 1, 0], [0, 0, 1]],
                            [[0, 1, 0], [1, 0, 1], [0, 1, 0]]], float)

    def __init__(self, pb: PlaneProblem, basis: str = "general", map_max_nnz: int = 6_000_000):
        if basis not in ("general", "trace"):
            raise ValueError(f"basis must be 'general' or 'trace', got {basis!r}")
        self.basis = self.BASIS_GENERAL if basis == "general" else self.BASIS_TRACE
        nI = len(pb.interior)
        self.nI = nI
        S = (abs(pb.Dxx) + abs(pb.Dxy) + abs(pb.Dyy)).tocsr()
        S.data[:] = 1.0
        cols, _, mask = _pad_rows(S)
        n, K = cols.shape
        r = np.repeat(np.arange(n), K)
        G = np.stack([np.asarray(D[r, cols.ravel()]).reshape(n, K) for D in (pb.Dxx, pb.Dxy, pb.Dyy)], axis=1)
        G *= mask[:, None, :]
        self.n = n
        self.h0 = np.stack([pb.hxx0, pb.hxy0, pb.hyy0], axis=1)
        # vertices in two groups by neighbour count, so that the few large (enlarged-ring, boundary)
        # neighbourhoods do not pad every block to their size
        cnt = mask.sum(1)
        kq = int(np.percentile(cnt, 95)) if n else 1
        self.groups = []
        keys = []
        # only the upper triangle (global row <= column) of every block is computed and summed: KtK is
        # symmetric, the lower half is a gather of the upper one (half the scatter work per iteration)
        for sel in (cnt <= kq, cnt > kq):
            idx = np.flatnonzero(sel)
            if idx.size == 0:
                continue
            k = max(int(cnt[idx].max()), 1)
            gc, gm, gG = cols[idx, :k], mask[idx, :k], G[idx, :, :k]
            vm = gm[:, :, None] & gm[:, None, :] & (gc[:, :, None] <= gc[:, None, :])
            flat = np.flatnonzero(vm.ravel())
            self.groups.append({"idx": idx, "cols": gc, "mask": gm, "G": gG,
                                "Gt": np.ascontiguousarray(gG.transpose(0, 2, 1)), "flat": flat,
                                "cm": gc[gm]})
            keys.append((gc[:, :, None] * nI + gc[:, None, :]).ravel()[flat])
        jc, jv, jm = _pad_rows(pb.Jn) if pb.Jn.shape[0] else (np.zeros((0, 1), np.int64), np.zeros((0, 1)),
                                                             np.zeros((0, 1), bool))
        self.jcols, self.jvals, self.jmask = jc, jv * jm, jm
        self.jn0 = pb.jn0
        jvm = jm[:, :, None] & jm[:, None, :] & (jc[:, :, None] <= jc[:, None, :])
        self._jflat = np.flatnonzero(jvm.ravel())
        self._jcm = jc[jm]
        keys.append((jc[:, :, None] * nI + jc[:, None, :]).ravel()[self._jflat])
        allk = np.concatenate(keys)
        uniq, inv = np.unique(allk, return_inverse=True)
        self.inv = inv
        self.nnz_upper = len(uniq)
        ru, cu = uniq // nI, uniq % nI
        off = ru != cu
        # full symmetric pattern: (r, c) and (c, r); src = the upper entry each full entry copies
        rf = np.r_[ru, cu[off]]
        cf = np.r_[cu, ru[off]]
        src = np.r_[np.arange(len(uniq)), np.flatnonzero(off)]
        order = np.argsort(rf * nI + cf, kind="stable")
        self.src = src[order]
        self.indices = cf[order].astype(np.int32)
        self.indptr = np.r_[0, np.cumsum(np.bincount(rf, minlength=nI))].astype(np.int32)
        T = len(self.basis)
        est = T * sum(len(g["flat"]) for g in self.groups) + len(self._jflat)
        self.map = self._linear_map() if est <= map_max_nnz else None

    def _linear_map(self):
        """Sparse (M, R) with data_upper = M q and Kᵀs = R q for q = (C_vt for every v and t, then
        L_k w_k): the assembly of ``assemble`` as one linear map (class docstring)."""
        n, nI, T = self.n, self.nI, len(self.basis)
        rows, cols, vals, rrows, rcols, rvals = [], [], [], [], [], []
        off = 0
        for g in self.groups:
            m, K = g["cols"].shape
            G, flat = g["G"], g["flat"]
            v, i, j = flat // (K * K), (flat // K) % K, flat % K
            vid = g["idx"][v]
            Gk = g["Gt"].reshape(m * K, 3)  # row v K + k: the three operator rows at column k of vertex v
            Gv_i, Gv_j = Gk[v * K + i], Gk[v * K + j]  # (F, 3)
            h0 = self.h0[g["idx"]]  # (m, 3)
            for t, B in enumerate(self.basis):
                # block entry (i, j) of G_vᵀ B G_v, and the right-hand side -G_vᵀ B h0_v, summed over the
                # nonzero entries of B (explicit products: einsum took 0.1 s per setup here)
                c = np.zeros(len(flat))
                rc = np.zeros(G.shape[::2])
                for a, b in zip(*np.nonzero(B)):
                    c += B[a, b] * Gv_i[:, a] * Gv_j[:, b]
                    rc += B[a, b] * G[:, a, :] * h0[:, b, None]
                rows.append(self.inv[off:off + len(flat)])
                cols.append(T * vid + t)
                vals.append(c)
                rrows.append(g["cols"][g["mask"]])
                rcols.append(np.broadcast_to((T * g["idx"] + t)[:, None], g["mask"].shape)[g["mask"]])
                rvals.append(-rc[g["mask"]])
            off += len(flat)
        nj = len(self.jn0)
        if nj:
            jv = self.jvals
            jb = (jv[:, :, None] * jv[:, None, :]).ravel()[self._jflat]
            kk = np.broadcast_to(np.arange(nj)[:, None, None], (nj,) + jv.shape[1:] * 2).ravel()[self._jflat]
            rows.append(self.inv[off:])
            cols.append(T * n + kk)
            vals.append(jb)
            rrows.append(self._jcm)
            rcols.append(np.broadcast_to(T * n + np.arange(nj)[:, None], self.jmask.shape)[self.jmask])
            rvals.append(-(self.jn0[:, None] * jv)[self.jmask])
        shape = (self.nnz_upper, T * n + nj)
        M = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=shape)
        R = sp.csr_matrix((np.concatenate(rvals), (np.concatenate(rrows), np.concatenate(rcols))),
                          shape=(nI, T * n + nj))
        M.eliminate_zeros()
        return M, R

    def coefficients(self, QA):
        """C (n, T) of symmetric QA (n, 3, 3) in the general basis."""
        if len(self.basis) != 6:
            raise ValueError("coefficients() needs the general basis")
        QA = np.asarray(QA, dtype=np.float64)
        return QA[:, [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]]

    def hess(self, u):
        out = np.empty((self.n, 3))
        for g in self.groups:
            out[g["idx"]] = np.matmul(g["G"], u[g["cols"]][:, :, None])[:, :, 0]
        return out + self.h0

    def assemble(self, u, C, wL, h=None):
        """C: (n, T) coefficients of A_v Q_v in the basis (for the general basis, ``coefficients(QA)``);
        wL: (nj,) = L_k w_k; h: the Hessian at u if already known (else computed).
        Returns NormalEquations of the energy."""
        C = np.asarray(C, dtype=np.float64)
        wL = np.asarray(wL, dtype=np.float64)
        if self.map is not None:
            M, R = self.map
            q = np.concatenate([C.ravel(), wL])
            data_u, Kts = M @ q, R @ q
        else:
            QA = np.einsum("nt,tij->nij", C, self.basis)
            data_u, Kts = self._assemble_blocks(QA, wL)
        KtK = sp.csr_matrix((data_u[self.src], self.indices, self.indptr), shape=(self.nI, self.nI))
        if h is None:
            h = self.hess(u)
        jmp = np.einsum("nk,nk->n", self.jvals, u[self.jcols]) + self.jn0 if len(wL) else np.zeros(0)
        # Σ_v hᵀ Q_v h = Σ_v Σ_t C_vt hᵀ B_t h
        if self.basis is self.BASIS_TRACE:
            a, b, c = h[:, 0], h[:, 1], h[:, 2]
            hBh = np.stack([a * a + b * b, b * b + c * c, 2.0 * b * (a + c)], axis=1)
        else:
            hBh = np.einsum("na,tab,nb->nt", h, self.basis, h)
        sq = float(np.sum(C * hBh) + wL @ (jmp * jmp))
        return NormalEquations(KtK, Kts, sq, rows=4 * len(h) + len(wL))

    def _assemble_blocks(self, QA, wL):
        """(upper data, Kᵀs) from the per-vertex block products (no precomputed map)."""
        parts = []
        Kts = np.zeros(self.nI)
        for g in self.groups:
            GQ = np.matmul(g["Gt"], QA[g["idx"]])  # (m,K,3)
            parts.append(np.matmul(GQ, g["G"]).ravel()[g["flat"]])  # upper entries of the (m,K,K) blocks
            # right-hand side: minimize (G u + h0)ᵀ QA (G u + h0) -> KtK u = -Gᵀ QA h0 (same for the jumps)
            rh = np.matmul(GQ, self.h0[g["idx"]][:, :, None])[:, :, 0]
            Kts -= np.bincount(g["cm"], weights=rh[g["mask"]], minlength=self.nI)
        if len(wL):
            jb = (wL[:, None, None] * self.jvals[:, :, None] * self.jvals[:, None, :])
            parts.append(jb.ravel()[self._jflat])
            rj = (wL * self.jn0)[:, None] * self.jvals
            Kts -= np.bincount(self._jcm, weights=rj[self.jmask], minlength=self.nI)
        data_u = np.bincount(self.inv, weights=np.concatenate(parts), minlength=self.nnz_upper)
        return data_u, Kts


def principal(a, b, c):
    """Eigen-decomposition of [[a, b], [b, c]] per vertex: (lam1 >= lam2, e1, e2) with unit eigenvectors."""
    m = 0.5 * (a + c)
    r = np.hypot(0.5 * (a - c), b)
    lam1, lam2 = m + r, m - r
    theta = 0.5 * np.arctan2(2 * b, a - c)
    e1 = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    e2 = np.stack([-np.sin(theta), np.cos(theta)], axis=-1)
    return lam1, lam2, e1, e2


def _irls_weight(lam, eps):
    return 1.0 / np.sqrt(lam * lam + eps)


def build_plane_gp(pb: PlaneProblem, *, formulation: str = "nuclear", irls_eps: float = 1e-2,
                   irls_eps_min: float = 1e-8, irls_eps_decay: float = 0.5, target_weight: float = 1.0,
                   constraint_weight: float = 1.0, u0=None):
    """Variables, constraint families and energy of the 2D guided projection: (Variables, [Constraint],
    [Energy]). Block "phi" holds the interior unknowns (scaled); "lam" (eigen formulation) λ₁, λ₂.

    irls_eps is ε of Equ. (15) at iteration 1 (scaled stress² units), multiplied by irls_eps_decay
    every iteration down to irls_eps_min. Iteration 0 uses w = 1 (a least-squares Hessian start)."""
    if formulation not in PLANE_FORMULATIONS:
        raise ValueError(f"formulation must be one of {PLANE_FORMULATIONS}, got {formulation!r}")
    nI = len(pb.interior)
    n = pb.n
    A = pb.area
    nj = len(pb.jlen)
    Dxx, Dxy, Dyy = pb.Dxx, pb.Dxy, pb.Dyy

    def eps_at(k):
        return max(irls_eps_min, irls_eps * irls_eps_decay ** max(k - 1, 0))

    var = Variables()
    var.add("phi", np.zeros(nI) if u0 is None else u0)
    if formulation == "eigen":
        var.add("lam", np.zeros((n, 2)))
    N = var.size
    iu = slice(0, nI)

    # without boundary members the jumps are a constraint family (held at 0), not part of the target
    counted = np.ones(nj) if pb.jumps_free else np.zeros(nj)

    def jump_rows(X, k):
        u = X[iu]
        if nj == 0:
            return sp.csr_matrix((0, N)), np.zeros(0)
        wj = counted * (np.ones(nj) if k == 0 else _irls_weight(pb.jumps(u), eps_at(k)))
        s = np.sqrt(pb.jlen * wj)
        Kj = sp.hstack([sp.diags(s) @ pb.Jn, sp.csr_matrix((nj, N - nI))]).tocsr()
        return Kj, -s * pb.jn0

    constraints = []
    if formulation == "nuclear":
        lq = LocalQuadratic(pb, basis="trace")

        def energy(X, k):
            u = X[iu]
            h = lq.hess(u)
            if k == 0:
                w00, w01, w11 = np.ones(n), np.zeros(n), np.ones(n)
                wj = counted.copy()
            else:
                l1, l2, e1, e2 = principal(h[:, 0], h[:, 1], h[:, 2])
                e = eps_at(k)
                q1, q2 = _irls_weight(l1, e), _irls_weight(l2, e)
                # W = (H² + ε I)^(-1/2) = Σ w_i e_i e_iᵀ
                w00 = q1 * e1[:, 0] ** 2 + q2 * e2[:, 0] ** 2
                w01 = q1 * e1[:, 0] * e1[:, 1] + q2 * e2[:, 0] * e2[:, 1]
                w11 = q1 * e1[:, 1] ** 2 + q2 * e2[:, 1] ** 2
                wj = counted * _irls_weight(pb.jumps(u), e) if nj else np.zeros(0)
            # tr(H W H) = hᵀ Q h for h = (a, b, c), Q = w00 B0 + w11 B1 + w01 B2 (LocalQuadratic.BASIS_TRACE)
            C = np.stack([w00, w11, w01], axis=1) * A[:, None]
            return lq.assemble(u, C, pb.jlen * wj, h=h)
    else:
        il = var.indices("lam")
        trace_ops = (Dxx + Dyy).tocsr()

        def trace_fn(X):
            u = X[iu]
            lam = X[il]
            a, b, c = pb.hessian(u)
            phi = lam[:, 0] + lam[:, 1] - (a + c)
            Jl = coo_jacobian(np.arange(n)[:, None], il, np.ones((n, 2)), (n, N))
            Ju = sp.hstack([-trace_ops, sp.csr_matrix((n, N - nI))])
            return phi, (Jl + Ju).tocsr()

        def det_fn(X):
            u = X[iu]
            lam = X[il]
            a, b, c = pb.hessian(u)
            phi = lam[:, 0] * lam[:, 1] - (a * c - b * b)
            Jl = coo_jacobian(np.arange(n)[:, None], il, lam[:, ::-1], (n, N))
            Ju = -(sp.diags(c) @ Dxx + sp.diags(a) @ Dyy - sp.diags(2 * b) @ Dxy)
            Ju = sp.hstack([Ju, sp.csr_matrix((n, N - nI))])
            return phi, (Jl + Ju).tocsr()

        constraints = [Constraint("C5_trace", trace_fn, constraint_weight),
                       Constraint("C5_det", det_fn, constraint_weight)]

        def energy(X, k):
            lam = X[il]
            if k == 0:
                w = np.ones((n, 2))
            else:
                w = _irls_weight(lam, eps_at(k))
            s = np.sqrt(A[:, None] * w)
            K = coo_jacobian(np.arange(2 * n).reshape(n, 2), il, s, (2 * n, N))
            Kj, sj = jump_rows(X, k)
            return sp.vstack([K, Kj]).tocsr(), np.concatenate([np.zeros(2 * n), sj])

    if nj and not pb.jumps_free:
        Jn_full = sp.hstack([pb.Jn, sp.csr_matrix((nj, N - nI))]).tocsr()

        def no_jump_fn(X):
            return pb.jumps(X[iu]), Jn_full

        constraints = constraints + [Constraint("no_boundary_member", no_jump_fn, constraint_weight)]
    energies = [Energy("target", energy, target_weight)]
    if formulation == "eigen":  # start λ at the eigenvalues of the initial Hessian
        a, b, c = pb.hessian(var.x0[iu])
        l1, l2, _, _ = principal(a, b, c)
        var._init[1] = np.c_[l1, l2].ravel()
    return var, constraints, energies


def solve_plane_gp(pb: PlaneProblem, *, iterations: int = 10, formulation: str = "nuclear", irls_eps: float = 1e-2,
                   irls_eps_min: float = 1e-8, irls_eps_decay: float = 0.5, target_weight: float = 1.0,
                   constraint_weight: float = 1.0, gp_eps: float = 1e-3, u0=None, backend="auto", progress=None):
    """IRLS / guided projection for the 2D problem (``iterations`` rounds). Returns (u, GPResult, info)
    with info["targets"] the scaled target after each round (index 0 = start) and info["setup_s"]."""
    t0 = time.perf_counter()
    var, constraints, energies = build_plane_gp(pb, formulation=formulation, irls_eps=irls_eps,
                                                irls_eps_min=irls_eps_min, irls_eps_decay=irls_eps_decay,
                                                target_weight=target_weight, constraint_weight=constraint_weight,
                                                u0=u0)
    setup = time.perf_counter() - t0
    nI = len(pb.interior)
    iu = slice(0, nI)
    iterates = []  # the targets are evaluated after the rounds, outside the solver's clock

    def cb(k, X, history):
        iterates.append(X[iu].copy())
        return True

    # "auto" here is the banded Cholesky: the 2D systems have a narrow band in RCM order, and LAPACK's banded
    # factorization is 2-5x faster than CHOLMOD on them (nodes/solver/linalg.py, BandedBackend); a band too
    # wide for it falls back to the sparse default
    be = make_backend("banded" if backend == "auto" else backend)
    t0 = time.perf_counter()
    res = solve(var, constraints, energies, max_iter=iterations, tol=0.0, step_tol=0.0, eps=gp_eps,
                backend=be, callback=cb, progress=progress)
    elapsed = time.perf_counter() - t0
    info = {"targets": [pb.target(x) for x in iterates], "time_s": elapsed, "setup_s": setup}
    return res.X[iu].copy(), res, info


def plane_stress_field(mesh: dict, pb: PlaneProblem, u: np.ndarray, extra: dict | None = None) -> dict:
    """StressField record (nodes/records.py) for the 2D mode: s = 0, φ in N*m, stresses in N/m.

    dir1/dir2 are the principal *stress* directions: if ∇²φ a = σ a then S (J a) = σ (J a)
    (Equ. (5): ∇²φ = Jᵀ S J), so dir_i = J a_i, the direction along which the members run."""
    V = np.asarray(mesh["V"], dtype=np.float64)
    a, b, c = pb.hessian(u)
    sc = pb.Fs / pb.L
    a, b, c = a * sc, b * sc, c * sc
    l1, l2, e1, e2 = principal(a, b, c)
    d1 = e1 @ JROT.T
    d2 = e2 @ JROT.T
    n = len(V)
    H = np.empty((n, 2, 2))
    H[:, 0, 0], H[:, 0, 1], H[:, 1, 0], H[:, 1, 1] = a, b, b, c
    rec = {
        "V": np.c_[V[:, :2], np.zeros(n)], "F": np.asarray(mesh["F"], dtype=np.int64),
        "phi": pb.phi_full(u) * pb.Fs * pb.L,
        "hessian_phi": H, "sigma1": l1, "sigma2": l2,
        "dir1": np.c_[d1, np.zeros(n)], "dir2": np.c_[d2, np.zeros(n)],
        "boundary_vertex": np.asarray(mesh["boundary_vertex"], dtype=bool),
        "vertex_support": np.asarray(mesh["vertex_support"], dtype=np.int8),
        "target": pb.target(u) * pb.Fs * pb.L,
        "member_mass_kg": 0.0,
        "boundary_jump": pb.jumps(u) * pb.Fs if len(pb.jlen) else np.zeros(0),
    }
    rec.update(pb.target_parts(u))
    if extra:
        rec.update(extra)
    return rec
