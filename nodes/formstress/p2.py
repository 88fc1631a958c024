"""Conforming P2 discretization of the 2D problem: an exact (upper-bound) evaluation of the continuum target.

The continuum target of the plane mode (paper section 2.3, Prop. 4; Equ. (5), (6)) is the total
variation of the Hessian measure D²φ of the Airy potential in the nuclear norm,

    T(φ) = ∫_D ‖∇²φ‖_* dA + Σ_creases ∫ |[∂φ/∂n]| ds,     ‖H‖_* = |κ₁| + |κ₂|,

where the creases are the lines across which ∇φ jumps (members), the domain boundary included: there
the jump is taken against the AiryStrip's exterior gradient ∇φʲ (a boundary member). ∇²φ = Jᵀ S J
(Equ. (5)), so κᵢ are the principal stresses (N/m, tension positive); a crease with gradient jump
j n (n its unit normal; the tangential part cannot jump for a continuous φ) carries the axial force
|j| (tension for a valley j > 0 in the orientation below), so T is Σ|f|ℓ of a truss-like continuum.

Discretization. φ is continuous and piecewise quadratic on the triangle mesh (P2 Lagrange: nodal
values at the vertices and the edge midpoints; local basis λ_k(2λ_k − 1) and 4λ_kλ_l with the
barycentric coordinates λ). Then

* per triangle t the Hessian H_t is constant: Σ_k 4 g_k g_kᵀ φ_k + Σ_{k<l} 4 (g_k g_lᵀ + g_l g_kᵀ) φ_kl
  with g_k = ∇λ_k, so the area term is exactly Σ_t A_t ‖H_t‖_*, and ‖H‖_* = max(|a+c|, ‖(a−c, 2b)‖)
  for H = [[a, b], [b, c]] (a second-order cone);
* across every mesh edge the gradient jump is normal to the edge and *linear* along it, so
  ∫_e |j| ds ≤ ℓ_e Σ_q w_q |j(s_q)| (composite trapezoid rule on ``jump_samples`` equally spaced
  points: the trapezoid rule over-estimates the integral of the convex function |linear|, and is
  exact where j keeps its sign);
* on a boundary edge φ must continue the strip (φ and its tangential derivative match): its three
  nodal values are fixed to the strip's linear function on that polygon edge (a quadratic that
  agrees with a linear function at three points of the edge is that linear function), and the jump
  is j = ∂φ/∂n − ∂φʲ/∂n (n outward).

Every such φ is an admissible stress function of the continuum problem, so the discrete target is
an upper bound of its value T(φ) ≥ the continuum optimum (= the Michell optimum Σ|f|ℓ): the P2
optimum converges to it from above as the mesh is refined, like the layout optimum of a ground
structure (tests/test_p2.py). Solved as an SOCP (cvxpy + Clarabel).

Units: lengths scaled by the span L, forces by F = max load (as in :mod:`nodes.formstress.plane`);
the returned fields are in SI (φ N·m, Hessian and σ N/m, target N·m).
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..airy import strip_boundary_data
from .convex import solve_conic
from .plane import strip_scales

__all__ = ["P2Problem", "build_p2_problem", "p2_face_hessian_at_vertices", "solve_p2_convex", "solve_plane_p2"]


class P2Problem:
    """The assembled P2 discretization (non-dimensional; see the module docstring).

    Attributes: n_vertices, edges (m,2) sorted, face_edges (nf,3) (local edge i is opposite vertex i),
    dofs (nf,6) = (v0, v1, v2, m0, m1, m2) global node ids (midpoint of edge e is node n_vertices + e),
    X (N,2) scaled node positions, free / fixed node ids, phi_fixed (scaled), Hxx/Hxy/Hyy (nf, N)
    sparse Hessian per face, area (nf,) scaled, Jm (nq, N) jump samples with constant j0, jw (nq,) their
    scaled quadrature weights, jedge (nq,) edge id of each sample, jboundary (nq,) bool, L, Fs.
    """

    def __init__(self, **kw):
        self.__dict__.update(kw)

    # --- evaluation on a full nodal vector (scaled) ---
    def phi_full(self, u):
        phi = np.empty(self.N)
        phi[self.free] = u
        phi[self.fixed] = self.phi_fixed
        return phi

    def hessian(self, phi):
        return self.Hxx @ phi, self.Hxy @ phi, self.Hyy @ phi

    def jumps(self, phi):
        return self.Jm @ phi + self.j0

    def target_parts(self, phi) -> dict:
        """Scaled parts: area (Σ A‖H‖_*), interior creases, boundary members (quadrature of |jump|)."""
        a, b, c = self.hessian(phi)
        nuc = np.maximum(np.abs(a + c), np.hypot(a - c, 2 * b))
        aj = self.jw * np.abs(self.jumps(phi))
        return {"area": float(self.area @ nuc), "interior_jumps": float(aj[~self.jboundary].sum()),
                "boundary_jumps": float(aj[self.jboundary].sum())}

    def target(self, phi) -> float:
        return float(sum(self.target_parts(phi).values()))


def _barycentric_gradients(X, F):
    """g (nf,3,2) = ∇λ_k of the linear barycentric coordinates, and the signed areas (nf,)."""
    p0, p1, p2 = X[F[:, 0]], X[F[:, 1]], X[F[:, 2]]
    e1, e2 = p1 - p0, p2 - p0
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    # [e1 e2]ᵀ [∇λ1 ∇λ2] = I  ->  rows of the inverse of [[e1x, e1y], [e2x, e2y]] transposed
    g1 = np.stack([e2[:, 1], -e2[:, 0]], axis=1) / det[:, None]
    g2 = np.stack([-e1[:, 1], e1[:, 0]], axis=1) / det[:, None]
    g = np.stack([-(g1 + g2), g1, g2], axis=1)
    return g, 0.5 * det


def _local_edges():
    """Local edge i of a triangle joins vertices (i+1)%3 and (i+2)%3; its midpoint is local dof 3+i."""
    return np.array([[1, 2], [2, 0], [0, 1]])


def p2_gradient_coeffs(g, lam):
    """Coefficients (nf,2,6) of ∇φ at the point with barycentric coordinates lam (nf,3) (or (3,)), on the
    local dofs (v0, v1, v2, m0, m1, m2): ∇[λ_k(2λ_k−1)] = (4λ_k − 1) g_k, ∇[4λ_jλ_k] = 4(λ_j g_k + λ_k g_j)."""
    lam = np.broadcast_to(np.asarray(lam, dtype=np.float64), (g.shape[0], 3))
    C = np.empty((g.shape[0], 2, 6))
    for k in range(3):
        C[:, :, k] = (4 * lam[:, k] - 1)[:, None] * g[:, k]
    for i, (j, k) in enumerate(_local_edges()):
        C[:, :, 3 + i] = 4 * (lam[:, j][:, None] * g[:, k] + lam[:, k][:, None] * g[:, j])
    return C


def p2_hessian_coeffs(g):
    """Coefficients (nf,3,6) of (a, b, c) = (φ_xx, φ_xy, φ_yy) per face on the local dofs."""
    C = np.empty((g.shape[0], 3, 6))
    for k in range(3):
        M = 4 * g[:, k, :, None] * g[:, k, None, :]
        C[:, :, k] = np.stack([M[:, 0, 0], M[:, 0, 1], M[:, 1, 1]], axis=1)
    for i, (j, k) in enumerate(_local_edges()):
        M = 4 * (g[:, j, :, None] * g[:, k, None, :] + g[:, k, :, None] * g[:, j, None, :])
        C[:, :, 3 + i] = np.stack([M[:, 0, 0], M[:, 0, 1], M[:, 1, 1]], axis=1)
    return C


def build_p2_problem(V2, F, boundary_vertex, vertex_edge, strip, *, jump_samples: int = 3) -> P2Problem:
    """Assemble the P2 discretization (module docstring) on the triangle mesh (V2 (n,2) m, F (nf,3)
    counter-clockwise), with the TriMesh's boundary_vertex / vertex_edge and the AiryStrip record.
    jump_samples >= 2: points per edge of the trapezoid rule for ∫|jump| ds (an upper bound)."""
    if jump_samples < 2:
        raise ValueError("jump_samples must be >= 2 (the trapezoid rule needs both end points)")
    V2 = np.asarray(V2, dtype=np.float64)[:, :2]
    F = np.asarray(F, dtype=np.int64)
    n, nf = len(V2), len(F)
    P = np.asarray(strip["polygon"], dtype=np.float64)
    npoly = len(P)
    grad = np.asarray(strip["grad"], dtype=np.float64)
    L, Fs, origin = strip_scales(strip)
    Xv = (V2 - origin) / L
    g, A = _barycentric_gradients(Xv, F)
    if np.any(A <= 0):
        raise ValueError("faces must be counter-clockwise and non-degenerate")
    # edges and the face -> edge map
    le = _local_edges()
    H = np.stack([F[:, le[:, 0]], F[:, le[:, 1]]], axis=-1)  # (nf,3,2) directed local edges
    Hs = np.sort(H, axis=-1).reshape(-1, 2)
    E, inv, cnt = np.unique(Hs, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(nf, 3)
    m = len(E)
    N = n + m
    dofs = np.c_[F, n + inv]
    X = np.vstack([Xv, 0.5 * (Xv[E[:, 0]] + Xv[E[:, 1]])])
    # Hessian per face
    Hc = p2_hessian_coeffs(g)
    rows = np.repeat(np.arange(nf), 6)
    Hxx, Hxy, Hyy = (sp.csr_matrix((Hc[:, i, :].ravel(), (rows, dofs.ravel())), shape=(nf, N)) for i in range(3))
    # jumps: outward normal derivative of each face at the samples of each of its edges, summed per edge
    S = np.linspace(0.0, 1.0, jump_samples)  # parameter along the global edge E[e,0] -> E[e,1]
    wq = np.full(jump_samples, 1.0 / (jump_samples - 1))
    wq[[0, -1]] *= 0.5
    ev = Xv[H[:, :, 1]] - Xv[H[:, :, 0]]  # (nf,3,2) local edge vectors (ccw: interior to the left)
    elen = np.linalg.norm(ev, axis=-1)
    nout = np.stack([ev[..., 1], -ev[..., 0]], axis=-1) / elen[..., None]  # outward normal (right side)
    aligned = H[:, :, 0] == E[inv, 0]  # local direction = global direction
    jr, jc, jv = [], [], []
    for i, (a, b) in enumerate(le):
        for q, s in enumerate(S):
            sl = np.where(aligned[:, i], s, 1.0 - s)  # local parameter from vertex a to vertex b
            lam = np.zeros((nf, 3))
            lam[:, a] = 1.0 - sl
            lam[:, b] = sl
            C = p2_gradient_coeffs(g, lam)  # (nf,2,6)
            cn = -np.einsum("fd,fdk->fk", nout[:, i], C)  # minus the outward normal derivative
            jr.append(np.repeat(inv[:, i] * jump_samples + q, 6))
            jc.append(dofs.ravel())
            jv.append(cn.ravel())
    nq = m * jump_samples
    Jm = sp.csr_matrix((np.concatenate(jv), (np.concatenate(jr), np.concatenate(jc))), shape=(nq, N))
    Jm.sum_duplicates()
    jedge = np.repeat(np.arange(m), jump_samples)
    eb = cnt == 1
    jboundary = eb[jedge]
    Eleng = np.linalg.norm(Xv[E[:, 1]] - Xv[E[:, 0]], axis=1)
    jw = Eleng[jedge] * np.tile(wq, m)
    # boundary edges: their (single) face's local direction is counter-clockwise along the boundary
    fb, ib = np.nonzero(eb[inv])
    ebid = inv[fb, ib]
    start = H[fb, ib, 0]
    ve = np.asarray(vertex_edge, dtype=np.int64)
    bmask = np.asarray(boundary_vertex, dtype=bool)
    if not (np.all(bmask[H[fb, ib, 0]]) and np.all(bmask[H[fb, ib, 1]])):
        raise ValueError("a mesh boundary edge has a vertex not flagged boundary_vertex")
    pe = ve[start]
    if np.any(pe < 0):
        raise ValueError("every boundary vertex needs its polygon edge (vertex_edge >= 0)")
    j0 = np.zeros(nq)
    # plus the strip's outward normal derivative (scaled: ∇φ / Fs)
    j0[ebid[:, None] * jump_samples + np.arange(jump_samples)] = np.sum(nout[fb, ib] * grad[pe], axis=1)[:, None] / Fs
    # fixed nodes: boundary vertices (strip values) and the midpoints of boundary edges (strip of their edge)
    bv = np.flatnonzero(bmask)
    phib, _ = strip_boundary_data(strip, V2[bv], ve[bv])
    mid_abs = 0.5 * (V2[E[ebid, 0]] + V2[E[ebid, 1]])
    phim, _ = strip_boundary_data(strip, mid_abs, pe)
    fixed = np.r_[bv, n + ebid]
    phi_fixed = np.r_[phib, phim] / (Fs * L)
    free_mask = np.ones(N, bool)
    free_mask[fixed] = False
    free = np.flatnonzero(free_mask)
    return P2Problem(n_vertices=n, n_faces=nf, N=N, V2=V2, F=F, edges=E, face_edges=inv, dofs=dofs, X=X,
                     free=free, fixed=fixed, phi_fixed=phi_fixed, Hxx=Hxx, Hxy=Hxy, Hyy=Hyy, area=A, Jm=Jm.tocsr(),
                     j0=j0, jw=jw, jedge=jedge, jboundary=jboundary, boundary_edges=np.flatnonzero(eb),
                     n_polygon=npoly, L=L, Fs=Fs, origin=origin)


def solve_p2_convex(pb: P2Problem, *, solver: str = "CLARABEL", verbose: bool = False, **solver_opts):
    """The SOCP min Σ A_t τ_t + Σ w_q s_q, τ_t ≥ |a+c|, τ_t ≥ ‖(a−c, 2b)‖, s_q ≥ |jump_q| over the free
    nodal values. Returns (phi full scaled (N,), info)."""
    import cvxpy as cp

    t0 = time.perf_counter()
    fr = pb.free
    c0 = np.zeros(pb.N)
    c0[pb.fixed] = pb.phi_fixed

    def split(M):
        M = M.tocsc()
        return M[:, fr].tocsr(), M @ c0

    (Ax, ax0), (Bx, bx0), (Cx, cx0), (Jx, jx0) = (split(M) for M in (pb.Hxx, pb.Hxy, pb.Hyy, pb.Jm))
    jx0 = jx0 + pb.j0
    u = cp.Variable(len(fr))
    a = Ax @ u + ax0
    b = Bx @ u + bx0
    c = Cx @ u + cx0
    t = cp.Variable(pb.n_faces)
    # |jump| = p + q with jump = p - q, p, q >= 0 (the jump operator appears once in the cone program)
    jp = cp.Variable(Jx.shape[0], nonneg=True)
    jq = cp.Variable(Jx.shape[0], nonneg=True)
    cons = [t >= cp.abs(a + c), cp.SOC(t, cp.vstack([a - c, 2 * b]), axis=0), Jx @ u + jx0 == jp - jq]
    prob = cp.Problem(cp.Minimize(pb.area @ t + pb.jw @ (jp + jq)), cons)
    if solver == "CLARABEL":
        # QDLDL: on these KKT systems 3-4x faster than the multi-threaded faer default on a loaded machine
        solver_opts.setdefault("direct_solve_method", "qdldl")
    used = solve_conic(prob, solver=solver, verbose=verbose, **solver_opts)
    if u.value is None:
        raise RuntimeError(f"P2 convex solve failed: status {prob.status}")
    phi = pb.phi_full(np.asarray(u.value, dtype=np.float64))
    st = prob.solver_stats
    return phi, {"target": pb.target(phi), "status": prob.status, "time_s": time.perf_counter() - t0,
                 "solver": used["solver"], "n_solver_attempts": len(used["attempts"]),
                 "iterations": int(st.num_iters) if st and st.num_iters is not None else None}


def p2_face_hessian_at_vertices(F, area, face_hessian, n):
    """Area-weighted average of the face Hessians (nf,2,2) over each vertex star: (n,2,2)."""
    F = np.asarray(F, dtype=np.int64)
    w = np.repeat(np.abs(area), 3)
    out = np.empty((n, 2, 2))
    den = np.bincount(F.ravel(), weights=w, minlength=n)
    for i, j in ((0, 0), (0, 1), (1, 1)):
        out[:, i, j] = np.bincount(F.ravel(), weights=w * np.repeat(face_hessian[:, i, j], 3), minlength=n) / den
    out[:, 1, 0] = out[:, 0, 1]
    return out


def solve_plane_p2(V2, F, boundary_vertex, vertex_edge, strip, *, jump_samples: int = 3, solver: str = "CLARABEL",
                   **solver_opts) -> dict:
    """Convex optimum of the P2 discretization (module docstring). Returns a dict (SI units):

    phi (n + m,) N·m at the P2 nodes (vertices first, then edge midpoints), phi_vertex (n,), nodes (n+m,2) m,
    hessian (nf,2,2) N/m per face, sigma1 >= sigma2 (nf,) N/m (eigenvalues of the face Hessian = principal
    stresses, Equ. (5)), jump (m, jump_samples) N: gradient jump samples per edge (boundary: against the
    strip), target_n_m = Σ A‖H‖_* + Σ ∫|jump| (N·m), area_term / interior_jump_term / boundary_term (N·m),
    n_vertices, n_nodes, n_free, status, time_s, problem (the P2Problem)."""
    from .plane import principal

    pb = build_p2_problem(V2, F, boundary_vertex, vertex_edge, strip, jump_samples=jump_samples)
    phi, info = solve_p2_convex(pb, solver=solver, **solver_opts)
    a, b, c = pb.hessian(phi)
    sc = pb.Fs / pb.L
    Hf = np.empty((pb.n_faces, 2, 2))
    Hf[:, 0, 0], Hf[:, 0, 1], Hf[:, 1, 0], Hf[:, 1, 1] = a * sc, b * sc, b * sc, c * sc
    l1, l2, _, _ = principal(a * sc, b * sc, c * sc)
    parts = pb.target_parts(phi)
    s = pb.Fs * pb.L
    return {"phi": phi * s, "phi_vertex": phi[:pb.n_vertices] * s, "nodes": pb.X * pb.L + pb.origin,
            "hessian": Hf, "sigma1": l1, "sigma2": l2,
            "jump": (pb.jumps(phi) * pb.Fs).reshape(-1, jump_samples),
            "target_n_m": sum(parts.values()) * s, "area_term": parts["area"] * s,
            "interior_jump_term": parts["interior_jumps"] * s, "boundary_term": parts["boundary_jumps"] * s,
            "n_vertices": int(pb.n_vertices), "n_nodes": int(pb.N), "n_free": len(pb.free),
            "status": info["status"], "time_s": info["time_s"], "iterations": info["iterations"], "problem": pb,
            "solver": info["solver"], "n_solver_attempts": info["n_solver_attempts"]}

