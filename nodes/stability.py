"""Linear buckling and second-order analysis of rigid-jointed 3D frames (EN 1993-1-1 5.2, 5.3).

Pure functions on arrays; the element, axes, loads and solver are those of :mod:`nodes.fem`.

Geometric stiffness (consistent, 12 x 12 per element, local axes of :func:`nodes.fem.member_axes`).
With the cubic Hermite shape functions ``H(x)`` of the Euler-Bernoulli element the second-order part of
the strain energy of an element with axial force ``N`` (tension positive) is

    U_G = N/2 int_0^L (v'^2 + w'^2) dx + N/2 (I_y + I_z)/A int_0^L theta_x'^2 dx,

the first term the rotation of the axis (Przemieniecki 1968, McGuire/Gallagher/Ziemian 2000 eq. 9.19),
the second the Wagner term of a doubly symmetric section under uniform N (polar radius of gyration
squared ``(I_y + I_z)/A``). Its Hessian is ``k_G = N int H'^T H' dx``: per bending plane
``N/(30 L) [[36, 3L, -36, 3L], [3L, 4L^2, -3L, -L^2], [-36, -3L, 36, -3L], [3L, -L^2, -3L, 4L^2]]`` on
``(v_i, rz_i, v_j, rz_j)`` (the x-z plane with ``ry = -w'`` flips the signs of the rotation rows/columns),
``N (I_y + I_z)/(A L) [[1, -1], [-1, 1]]`` on the twists; no axial terms (``N/L << EA/L``). A test
integrates ``H'^T H'`` by Gauss quadrature and compares.

Linear buckling: the load factor ``alpha`` of a load case solves ``(K + alpha K_G) phi = 0`` on the
free DOFs, ``K_G`` built from the element axial forces of the first-order solution. With ``B = -K_G``
(positive for compression) and ``mu = 1/alpha`` this is ``B phi = mu K phi``: a symmetric generalized
problem with the SPD ``K`` as the metric. scipy ``eigsh`` (ARPACK mode 2, ``which='LA'``) runs it with
``Minv`` = the factorization of ``K`` already used for the static solve, i.e. the shift-invert
iteration ``K^-1 B`` about ``alpha = 0``: the largest ``mu`` is the smallest positive ``alpha``.
Members are split into ``n_sub`` elements (interior nodes internal to the analysis); one element per
member overestimates a pinned Euler column by 21.6 %, four by < 0.1 %.

Second-order analysis, on the geometry with an equivalent imperfection ``V + e_0 phi``
(:func:`second_order`). Default model ``"consistent"``: each element is total-Lagrangian with the
moderate-rotation (von Karman) axial strain of its mean, ``eps = (u_j - u_i)/L + q^T g q / (2 L)`` with
``g = int H'^T H' dx`` the geometric stiffness per unit axial force above (so ``q^T g q / 2`` is
``1/2 int (v'^2 + w'^2) dx`` plus the Wagner term), ``N = P0 + EA eps`` (P0 a prestress); the element
energy ``EA L eps^2 / 2 + P0 L eps + q^T k_b q / 2`` (``k_b`` the bending and torsion part of the linear
element) gives the internal forces ``N (b + g q) + k_b q`` (``b`` the unit elongation vector) and the
symmetric tangent ``k_b + EA/L (b + g q)(b + g q)^T + N g``, solved by Newton (Cholesky of the tangent;
not positive definite: beyond a limit point), with load steps of 1/2 and 1/4 if Newton fails at the full
load. Alternative ``"p_delta"``: the axial strain linear in the displacements and ``(K + K_G(N_k)) u_k = F``
iterated on ``N`` (Picard, ``K + K_G(N_k)`` factorized afresh each step, under-relaxed while the change
grows). The P-Delta model lacks the coupling of the axial strain with the transverse displacements (the
arching of a shallow shell): on the 60-member gridshell of the demo with 4.5 m members, one half-plan ULS
combination (alpha_cr 4.5) with a span/300 imperfection has no P-Delta equilibrium (a spurious limit
point between 0.9 and 1.0 of the load), while the corotational total-energy model of the tests carries
it with a positive definite tangent, and the consistent model agrees with that within 0.13 % of the
largest translation and 0.6 % of the largest rotation (first-order: 33 % off). On the full-plan
combination, where both models converge: consistent 0.14 %, P-Delta 11 %, first-order 18 % off. A modified
Newton that keeps the factorization of ``K + K_G(N_0)`` (``N_0`` the first-order forces of the perfect
geometry) is no option either: there the imperfection changes the axial forces by 8 % of the largest
one (24 members change sign), ``I - (K + K_G(N_0))^-1 (K + K_G(N))`` has spectral radius 1.10 and the
iteration diverges. The member forces are the element end forces (internal minus the member loads'
consistent forces).
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .fem import (
    MechanismError,
    _equivalent_loads_local,
    _scatter,
    assemble_frame,
    factor_free,
    force_resultants,
    member_forces,
    prestress_loads_local,
    solve_frame,
)

__all__ = [
    "assemble_geometric",
    "buckling_modes",
    "design_check",
    "element_counts",
    "frame_stability",
    "geometric_stiffness_local",
    "second_order",
    "subdivide_frame",
]


def geometric_stiffness_local(L, N, A, Iy, Iz, truss=None) -> np.ndarray:
    """Consistent local geometric stiffness matrices (m,12,12) for axial forces ``N`` (N, tension
    positive): bending terms of both planes and the torsional (Wagner) term (module docstring).
    ``truss`` (m,) bool marks pin-ended members without bending stiffness (cables): their matrix is the
    string term ``N/L [[1, -1], [-1, 1]]`` on the transverse translations (v, w) only."""
    L, N, A, Iy, Iz = (np.asarray(x, dtype=np.float64) for x in (L, N, A, Iy, Iz))
    m = L.shape[0]
    kg = np.zeros((m, 12, 12))
    base = np.array([[36, 3, -36, 3], [3, 4, -3, -1], [-36, -3, 36, -3], [3, -1, -3, 4]], dtype=np.float64)
    c = N / (30.0 * L)
    for idx, sgn in (((1, 5, 7, 11), 1.0), ((2, 4, 8, 10), -1.0)):
        sc = np.stack([np.ones(m), sgn * L, np.ones(m), sgn * L], axis=1)
        ii = np.array(idx)
        kg[:, ii[:, None], ii[None, :]] = c[:, None, None] * base[None] * sc[:, :, None] * sc[:, None, :]
    t = N * (Iy + Iz) / (A * L)
    kg[:, 3, 3] = kg[:, 9, 9] = t
    kg[:, 3, 9] = kg[:, 9, 3] = -t
    if truss is not None and np.any(truss):
        tr = np.flatnonzero(np.asarray(truss, dtype=bool))
        kg[tr] = 0.0
        c = N[tr] / L[tr]
        for a, b in ((1, 7), (2, 8)):
            kg[tr, a, a] = kg[tr, b, b] = c
            kg[tr, a, b] = kg[tr, b, a] = -c
    return kg


def assemble_geometric(T, dofs, kg_local, n: int) -> sp.csc_matrix:
    """Global geometric stiffness (n x n, csc) from local matrices (m,12,12), transformations T and DOFs."""
    Ke = np.einsum("eji,ejk,ekl->eil", T, kg_local, T, optimize=True)
    rows = np.broadcast_to(dofs[:, :, None], Ke.shape).ravel()
    cols = np.broadcast_to(dofs[:, None, :], Ke.shape).ravel()
    K = sp.csc_matrix((Ke.ravel(), (rows, cols)), shape=(n, n))
    K.sum_duplicates()
    return K


def subdivide_frame(V, edges, n_sub) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split each member into ``n_sub`` equal elements (an int, or one count per member).

    Returns ``(Vs, es, parent)``: the original vertices first (same indices), then the interior nodes
    member by member; elements in order along each member, members one after the other; ``parent`` the
    member of each element."""
    V = np.asarray(V, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64)
    nv, m = V.shape[0], edges.shape[0]
    n = np.broadcast_to(np.asarray(n_sub, dtype=np.int64), (m,))
    if np.any(n < 1):
        raise ValueError("n_sub must be >= 1")
    parent = np.repeat(np.arange(m), n)
    if np.all(n == 1):
        return V.copy(), edges.copy(), parent
    start = np.concatenate([[0], np.cumsum(n)[:-1]])
    k = np.arange(parent.size) - start[parent]                       # position of the element in its member
    n_in = n - 1
    in_start = nv + np.concatenate([[0], np.cumsum(n_in)[:-1]])
    # node at station k (0..n) of member e: vertex i for k = 0, j for k = n, else interior in_start + k - 1
    def node(e, kk):
        return np.where(kk == 0, edges[e, 0], np.where(kk == n[e], edges[e, 1], in_start[e] + kk - 1))
    es = np.stack([node(parent, k), node(parent, k + 1)], axis=1)
    em = np.repeat(np.arange(m), n_in)
    t = (np.arange(em.size) - np.concatenate([[0], np.cumsum(n_in)[:-1]])[em] + 1) / n[em]
    Vi = V[edges[em, 0]] + t[:, None] * (V[edges[em, 1]] - V[edges[em, 0]])
    return np.vstack([V, Vi]), es, parent


def unique_imperfection_scale(phi, k_local, T, dofs, N, alpha_cr, A, W, f_y, alpha, gamma_m1=1.0, stub=None):
    """EN 1993-1-1 5.3.2(11): the factor ``s`` of the unique global and local imperfection
    ``eta_init = s eta_cr`` in the shape of the buckling mode ``phi`` (full DOF vector), ``s = e0 N_cr /
    (E I |eta_cr''|)`` at the critical cross-section, with

        e0 = alpha (lambda - 0.2) M_Rk / N_Rk (1 - chi lambda^2 / gamma_M1) / (1 - chi lambda^2),
        lambda = sqrt(alpha_ult,k / alpha_cr),

    ``alpha_ult,k = N_Rk / N_Ed`` (no buckling) of the critical cross-section, ``N_Rk = A f_y``. The
    critical cross-section (EN 1993-1-1 leaves its choice open): the compressed element with the largest
    ``N_Ed / N_Rk x M_e``, ``M_e`` the mode's bending moment there (an element the mode does not bend is not
    critical for it; for a uniform column: mid-span), ``M_Rk = W f_y``, ``chi`` the buckling curve's reduction
    at ``lambda`` (imperfection factor ``alpha``), ``N_cr = alpha_cr N_Ed`` there and ``E I eta_cr''`` the bending
    moment of the mode at that element (the larger end value of ``k_local T phi``, which is exact for the cubic
    element).
    ``N`` (ms,) element axial forces of the combination (tension positive), the section arrays (ms,) per
    element. Returns ``(s, e0, element)``; ``s`` nan without compression or where the mode does not bend the
    critical cross-section."""
    N = np.asarray(N, dtype=np.float64)
    comp = N < 0
    if stub is not None:
        comp &= ~np.asarray(stub, dtype=bool)
    if not comp.any() or not np.isfinite(alpha_cr) or alpha_cr <= 0:
        return float("nan"), float("nan"), -1
    A, W, alpha = (np.broadcast_to(np.asarray(x, dtype=np.float64), N.shape) for x in (A, W, alpha))
    NRk = A * f_y
    a_ult = np.where(comp, NRk / np.where(comp, -N, 1.0), np.inf)
    fm = np.einsum("eij,ej->ei", k_local, np.einsum("eij,ej->ei", T, np.asarray(phi, dtype=np.float64)[dofs]))
    Me = np.maximum(np.hypot(fm[:, 4], fm[:, 5]), np.hypot(fm[:, 10], fm[:, 11]))
    score = np.where(comp, Me / a_ult, -np.inf)
    e = int(np.argmax(score))
    if not score[e] > 0:
        return float("nan"), float("nan"), -1
    lam = float(np.sqrt(a_ult[e] / alpha_cr))
    if lam <= 0.2:
        return 0.0, 0.0, e
    ph = 0.5 * (1.0 + alpha[e] * (lam - 0.2) + lam**2)
    chi = min(1.0, 1.0 / (ph + np.sqrt(max(ph**2 - lam**2, 0.0))))
    c = chi * lam**2
    ratio = 1.0 if gamma_m1 == 1.0 or abs(1.0 - c) < 1e-12 else (1.0 - c / gamma_m1) / (1.0 - c)
    e0 = float(alpha[e] * (lam - 0.2) * W[e] / A[e] * ratio)
    return e0 * alpha_cr * float(-N[e]) / float(Me[e]), e0, e


def _kg(asm, N, A, Iy, Iz, truss=None) -> np.ndarray:
    """Geometric stiffness of the elements of an assembled frame (``asm``: :func:`nodes.fem.assemble_frame`
    or :func:`nodes.fem.solve_frame` output); zero for stubs (rigid links)."""
    kg = geometric_stiffness_local(np.where(asm["stub"], 1.0, asm["L"]), N, A, Iy, Iz, truss)
    kg[asm["stub"]] = 0.0
    return kg


def element_counts(V, edges, n_sub: int, truss=None) -> np.ndarray:
    """Elements per member in the stability analyses: ``n_sub``, one for cables (``truss``) and for stubs
    (members shorter than :data:`nodes.fem.STUB_REL` of the median member length)."""
    from .fem import STUB_REL

    V = np.asarray(V, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64)
    L = np.linalg.norm(V[edges[:, 1]] - V[edges[:, 0]], axis=1)
    one = L < STUB_REL * (float(np.median(L)) if L.size else 0.0)
    if truss is not None:
        one |= np.asarray(truss, dtype=bool)
    return np.where(one, 1, int(n_sub))


def buckling_modes(solve_loads, KG: sp.spmatrix, n_modes: int = 3, tol: float = 1e-8, v0=None):
    """Smallest positive load factors ``alpha`` of ``(K + alpha K_G) phi = 0`` and their modes.

    ``solve_loads`` is the factorization of ``K`` from :func:`nodes.fem.factor_free` (reused as the
    inverse operator); ``KG`` the global geometric stiffness (n x n). Returns ``(alpha (k,), modes
    (k, n))`` in ascending alpha, modes zero on the restrained DOFs and normalized to unit max-norm;
    ``alpha`` is ``inf`` (and the mode zero) where fewer than ``k`` positive values exist (no
    compression). ``v0`` (n,) an optional start vector (e.g. the mode of a previous, similar analysis)."""
    free, s, Ks, solve = solve_loads.free, solve_loads.scale, solve_loads.Ks, solve_loads.solve_scaled
    nf = len(free)
    n = KG.shape[0]
    alphas = np.full(n_modes, np.inf)
    modes = np.zeros((n_modes, n))
    if nf == 0:
        return alphas, modes
    Bs = (-(KG[free][:, free]).tocsc()).multiply(s[:, None]).multiply(s[None, :]).tocsr()
    if Bs.nnz == 0 or abs(Bs).max() == 0:
        return alphas, modes
    k = min(n_modes, nf - 1) if nf > 1 else 1
    if nf <= 40:  # tiny systems: dense (ARPACK needs k < n)
        import scipy.linalg as sla
        mu, Y = sla.eigh(Bs.toarray(), Ks.toarray())
        order = np.argsort(mu)[::-1][:k]
        mu, Y = mu[order], Y[:, order]
    else:
        Minv = spla.LinearOperator((nf, nf), matvec=lambda x: np.asarray(solve(x)).ravel(), dtype=np.float64)
        start = np.ones(nf) if v0 is None else np.asarray(v0, dtype=np.float64)[free] / s + 1e-3 * np.ones(nf)
        mu, Y = spla.eigsh(Bs, k=k, M=Ks.tocsr(), Minv=Minv, which="LA", tol=tol, v0=start,
                           ncv=min(nf, max(2 * k + 1, 20)), maxiter=5000)
        order = np.argsort(mu)[::-1]
        mu, Y = mu[order], Y[:, order]
    pos = mu > 0
    for j in range(k):
        if not pos[j]:
            continue
        alphas[j] = 1.0 / mu[j]
        phi = np.zeros(n)
        phi[free] = Y[:, j] * s
        modes[j] = phi / np.abs(phi).max()
    return alphas, modes


def _translations_max_norm(phi: np.ndarray, nv: int) -> float:
    """Largest translation norm of a mode at the first nv nodes (all nodes if those do not move)."""
    t = np.linalg.norm(phi.reshape(-1, 6)[:, :3], axis=1)
    peak = float(t[:nv].max()) if nv else 0.0
    return peak if peak > 0 else max(float(t.max()), 1e-300)


def _second_order_consistent(asm, F, f_q, q_loc, free, EA, P0, g, *, tol, max_iter, solver, failed,
                             steps=(1.0, 0.5, 0.25)) -> dict:
    """Newton on the total-Lagrangian element with the moderate-rotation axial strain (module docstring):
    ``eps = (u_j - u_i)/L + q^T g q / (2 L)``, ``N = P0 + EA eps``, internal forces ``f = N (b + g q) + k_b q``,
    symmetric tangent ``k_b + EA/L (b + g q)(b + g q)^T + N g``. Load stepping: the full load first; if
    Newton fails there, increments of ``steps[1]``, then ``steps[2]`` of it."""
    L, T, k, dofs, stub = asm["L"], asm["T"], asm["k_local"], asm["dofs"], asm["stub"]
    n = asm["K"].shape[0]
    kb = k.copy()
    kb[~stub, 0, 0] = kb[~stub, 6, 6] = kb[~stub, 0, 6] = kb[~stub, 6, 0] = 0.0   # stubs (rigid links) stay linear
    EA = np.where(stub, 0.0, EA)
    b = np.zeros(12)
    b[0], b[6] = -1.0, 1.0
    Fn = max(float(np.abs(F[free]).max()), 1e-30)
    it_total = 0

    def state(U):
        ql = np.einsum("eij,ej->ei", T, U[dofs])
        gq = np.einsum("eij,ej->ei", g, ql)
        N = P0 + EA * ((ql[:, 6] - ql[:, 0]) + 0.5 * np.einsum("ei,ei->e", ql, gq)) / L
        c = b[None, :] + gq
        f = N[:, None] * c + np.einsum("eij,ej->ei", kb, ql)
        return N, c, f

    def newton(U, lam):
        nonlocal it_total
        for _ in range(max_iter):
            it_total += 1
            N, c, f = state(U)
            R = lam * F - _scatter(dofs, np.einsum("eji,ej->ei", T, f)[None], n)[0]
            kt = kb + (EA / L)[:, None, None] * c[:, :, None] * c[:, None, :] + N[:, None, None] * g
            try:
                sl, _ = factor_free(assemble_geometric(T, dofs, kt, n), free, solver, diagnose=False)
            except MechanismError:      # tangent not positive definite: beyond the limit point
                return None
            dU = np.asarray(sl(R[None]))[0]
            if not np.all(np.isfinite(dU)):
                return None
            U = U + dU
            if np.abs(dU).max() <= tol * max(np.abs(U).max(), 1e-30) and np.abs(R[free]).max() <= 1e-3 * Fn:
                return U
        return None

    U = newton(np.zeros(n), 1.0)
    for h in steps[1:]:
        if U is not None:
            break
        U = np.zeros(n)
        for lam in np.arange(h, 1.0 + 1e-9, h):
            U = newton(U, float(lam))
            if U is None:
                break
    if U is None:
        return dict(failed, iterations=it_total)
    N, c, f = state(U)
    f_loc, N_i, N_j, N_end, M_max = force_resultants(f[None] - f_q, q_loc, L)
    return {"u": U.reshape(-1, 6), "end_forces": f_loc[0], "axial_force": 0.5 * (N_i[0] + N_j[0]),
            "axial_force_end": N_end[0], "moment_max": M_max[0], "iterations": it_total, "converged": True}


def second_order(V, edges, sections, supports, P, q, N0, *, tol: float = 1e-4, max_iter: int = 30,
                 solver: str = "auto", initial_axial_force=None, truss=None, model: str = "consistent") -> dict:
    """Second-order analysis on the given geometry (module docstring): ``model`` ``"consistent"`` (default;
    moderate-rotation axial strain, Newton with the symmetric tangent; ``N0`` unused) or ``"p_delta"``
    (linear axial strain with the consistent geometric stiffness K_G(N), Picard iteration from ``N0``).

    ``P`` (nv,6) nodal loads, ``q`` (m,3) member loads (global, N/m), ``N0`` (m,) start axial forces
    (e.g. the first-order ones), ``initial_axial_force`` (m,) a prestress (N; :func:`nodes.fem.solve_frame`),
    ``truss`` (m,) bool cables (string geometric stiffness). Converged: the Newton step ``max|du| <= tol max|u|``
    (and the residual <= 1e-3 of the largest load), resp. for ``"p_delta"`` ``max|dN| <= tol max|N|`` and
    ``max|du| <= tol max|u|``; otherwise (``max_iter`` steps per load step, or a tangent that is not positive
    definite) ``converged`` is false and ``u`` and the forces are inf (``"p_delta"`` after ``max_iter``: the last
    iterate).
    Returns ``u`` (nv,6), ``end_forces`` (m,12) local, ``axial_force`` (m,) mid value, ``axial_force_end``
    (m,) end value of larger magnitude, ``moment_max`` (m,), ``iterations``, ``converged``."""
    V = np.asarray(V, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64)
    nv, m = V.shape[0], edges.shape[0]
    asm = assemble_frame(V, edges, sections)
    L, R, T, k, dofs = asm["L"], asm["R"], asm["T"], asm["k_local"], asm["dofs"]
    q = np.asarray(q, dtype=np.float64).reshape(1, m, 3)
    q_loc = np.einsum("eab,ceb->cea", R, q)
    f_eq_loc = _equivalent_loads_local(L, q_loc)
    if initial_axial_force is not None:
        f_eq_loc = f_eq_loc + prestress_loads_local(initial_axial_force, 1, m)
    F = np.asarray(P, dtype=np.float64).reshape(1, -1) + _scatter(dofs, np.einsum("eji,cej->cei", T, f_eq_loc), 6 * nv)
    free = np.flatnonzero(~np.asarray(supports, dtype=bool).ravel())
    A, Iy, Iz = (np.asarray(sections[x], dtype=np.float64) for x in ("A", "Iy", "Iz"))
    N = np.asarray(N0, dtype=np.float64).copy()
    converged = False
    inf = np.full(m, np.inf)
    failed = {"u": np.full((nv, 6), np.inf), "end_forces": np.full((m, 12), np.inf), "axial_force": inf,
              "axial_force_end": inf, "moment_max": inf, "iterations": 0, "converged": False}
    if model == "consistent":
        P0 = np.zeros(m) if initial_axial_force is None else np.broadcast_to(
            np.asarray(initial_axial_force, dtype=np.float64), (m,))
        f_q = _equivalent_loads_local(L, q_loc)                       # member loads only (P0 enters N)
        F_q = np.asarray(P, dtype=np.float64).ravel() + _scatter(dofs, np.einsum("eji,cej->cei", T, f_q), 6 * nv)[0]
        EA = np.broadcast_to(np.asarray(sections["E"], dtype=np.float64), (m,)) * A
        return _second_order_consistent(asm, F_q, f_q, q_loc, free, EA, P0,
                                        _kg(asm, np.ones(m), A, Iy, Iz, truss),
                                        tol=tol, max_iter=max_iter, solver=solver, failed=failed)
    if model != "p_delta":
        raise ValueError(f"model must be 'consistent' or 'p_delta', got {model!r}")
    # Picard iteration on the axial forces with the secant matrix K + K_G(N_k), factorized afresh each
    # step (module docstring: a tangent kept from N0 diverges on coarse shells)
    omega, prev_change, U_prev, it = 1.0, np.inf, None, 0
    for it in range(1, max_iter + 1):
        kg = _kg(asm, N, A, Iy, Iz, truss)
        try:
            solve_loads, _ = factor_free(asm["K"] + assemble_geometric(T, dofs, kg, 6 * nv), free, solver,
                                         diagnose=False)
        except MechanismError:  # K + K_G(N) not positive definite: beyond the critical load of this state
            return dict(failed, iterations=it)
        U = solve_loads(F)
        f_loc, N_i, N_j, N_end, M_max = member_forces(k + kg, T, dofs, U, f_eq_loc, q_loc, L)
        N_new = 0.5 * (N_i[0] + N_j[0])
        if not (np.all(np.isfinite(N_new)) and np.all(np.isfinite(U))):
            return dict(failed, iterations=it)
        change = np.abs(N_new - N).max() / max(np.abs(N_new).max(), 1e-30)
        du = np.inf if U_prev is None else np.abs(U - U_prev).max() / max(np.abs(U).max(), 1e-30)
        if change <= tol and du <= tol:
            converged = True
            N = N_new
            break
        if change > prev_change:          # not contracting: under-relax the axial-force update
            omega = max(0.5 * omega, 0.125)
        prev_change, U_prev = change, U
        N = N + omega * (N_new - N)
    if converged:  # member forces consistent with the converged axial forces (they differ by <= tol)
        kg = _kg(asm, N, A, Iy, Iz, truss)
        f_loc, N_i, N_j, N_end, M_max = member_forces(k + kg, T, dofs, U, f_eq_loc, q_loc, L)
        N = 0.5 * (N_i[0] + N_j[0])
    return {"u": U.reshape(nv, 6), "end_forces": f_loc[0], "axial_force": N, "axial_force_end": N_end[0],
            "moment_max": M_max[0], "iterations": it, "converged": converged}


def _per_member(values_elem: np.ndarray, parent: np.ndarray, m: int, how: str) -> np.ndarray:
    """Reduce element values (..., ms) to members: 'absmax' keeps the signed value of largest magnitude,
    'max' the maximum, 'sum' the sum (elements of a member are contiguous, ``parent`` sorted)."""
    v = np.asarray(values_elem)
    cnt = np.bincount(parent, minlength=m)
    start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
    nmax = int(cnt.max())
    k = np.arange(nmax)
    idx = start[:, None] + np.minimum(k[None, :], cnt[:, None] - 1)     # (m, nmax), padded by the last element
    r = v[..., idx]
    if how == "sum":
        return np.where(k[None, :] < cnt[:, None], r, 0.0).sum(axis=-1)
    if how == "max":
        return r.max(axis=-1)
    j = np.abs(r).argmax(axis=-1)
    return np.take_along_axis(r, j[..., None], axis=-1)[..., 0]


def frame_stability(V, edges, sections, supports, P, q, *, uls, n_sub: int = 4, n_modes: int = 3,
                    imperfection: float = 0.0, first_order_limit: float = 10.0, second_order_tol: float = 1e-4,
                    solver: str = "auto", buckling_for=None, v0=None, second_order_forces: bool = True,
                    truss=None, prestress=None, imperfection_rule: str = "amplitude") -> dict:
    """Linear buckling per ULS combination and (where ``alpha_cr < first_order_limit``) second-order
    forces with an equivalent imperfection of amplitude ``imperfection`` (m) in the shape of the
    combination's first mode (EN 1993-1-1 5.2.1(3), 5.3.2(11); docs/structural.md).

    ``P`` (nc,nv,6) nodal loads and ``q`` (nc,m,3) member loads (global, N/m) of the combinations,
    ``uls`` (nc,) bool: which are ULS combinations (buckling and second order only for those);
    ``buckling_for`` optional (nc,) bool restricting the buckling analysis further (the others get
    ``alpha_cr = nan`` and first-order forces). Members are split into ``n_sub`` elements. ``v0``: optional
    {combination: full mode vector} start vectors of the eigen solver (``modes_full`` of a previous call).
    ``second_order_forces=False`` skips the second-order analyses (buckling only; forces first-order).
    ``truss`` (m,) bool: cables (one element, string geometric stiffness); ``prestress`` (m,) N: their
    pretension (an initial axial force, in every combination). ``imperfection_rule``: ``"amplitude"`` (the
    mode scaled to ``imperfection`` m at its peak translation) or ``"en1993"`` (the unique imperfection of
    EN 1993-1-1 5.3.2(11), :func:`unique_imperfection_scale`, from ``sections`` ``W``, ``f_y``, ``alpha``,
    ``gamma_m1``; ``imperfection`` where the rule gives none: no compression or no bending at the critical
    cross-section). Output ``imperfection_m`` (nc,): the amplitude used (peak translation, m; nan: none).

    Returns per combination (leading axis nc): ``alpha_cr`` (nc, n_modes) ascending (inf: no
    compression; nan: not analysed), ``second_order`` (nc,) bool, ``converged`` (nc,) bool,
    ``axial_force_end`` (nc,m) and ``moment_max`` (nc,m) per member (second-order where used; inf
    where ``alpha_cr <= 1``: no second-order equilibrium), ``axial_force_first_order`` (nc,m),
    ``u_first_order`` (nc,nv,6) at the structure's vertices, ``u`` (nc,nv,6) (second-order where used),
    ``mode`` (nc, nv, 3) translations of the first mode at the structure's vertices (max norm 1),
    ``mode_energy`` (nc, m) each member's share of the modes' strain energy phi^T K phi (largest over
    the ``n_modes`` modes: the low global modes of a gridshell lie close together),
    ``n_dof``, ``time_linear_s``, ``time_buckling_s``, ``time_second_order_s``.
    """
    t0 = time.perf_counter()
    V = np.asarray(V, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64)
    nv, m = V.shape[0], edges.shape[0]
    P = np.asarray(P, dtype=np.float64).reshape(-1, nv, 6)
    nc = P.shape[0]
    q = np.broadcast_to(np.asarray(q, dtype=np.float64).reshape(-1, m, 3), (nc, m, 3))
    uls = np.broadcast_to(np.asarray(uls, dtype=bool), (nc,))
    do_buck = uls.copy() if buckling_for is None else uls & np.asarray(buckling_for, dtype=bool)
    truss = np.zeros(m, bool) if truss is None else np.asarray(truss, dtype=bool)
    Vs, es, parent = subdivide_frame(V, edges, element_counts(V, edges, n_sub, truss))
    tr_s = truss[parent]
    pre_s = None if prestress is None else np.asarray(prestress, dtype=np.float64)[parent]
    ns = Vs.shape[0]
    sec_s = {k: (np.asarray(v)[parent] if np.ndim(v) == 1 and len(v) == m else v) for k, v in sections.items()
             if k in ("A", "Iy", "Iz", "J", "E", "G")}
    sup_s = np.zeros((ns, 6), dtype=bool)
    sup_s[:nv] = np.asarray(supports, dtype=bool).reshape(nv, 6)
    Ps = np.zeros((nc, ns, 6))
    Ps[:, :nv] = P
    qs = q[:, parent]
    lin = solve_frame(Vs, es, sec_s, sup_s, Ps, qs, solver=solver, initial_axial_force=pre_s)
    t1 = time.perf_counter()
    N_el = lin["axial_force"]                                     # (nc, ms) mid values
    out = {
        "alpha_cr": np.full((nc, n_modes), np.nan), "second_order": np.zeros(nc, dtype=bool),
        "converged": np.ones(nc, dtype=bool), "iterations": np.zeros(nc, dtype=np.int64),
        "axial_force_first_order": _per_member(lin["axial_force_end"], parent, m, "absmax"),
        "moment_max_first_order": _per_member(lin["moment_max"], parent, m, "max"),
        "u_first_order": lin["u"][:, :nv].copy(), "mode": np.zeros((nc, nv, 3)), "mode_energy": np.zeros((nc, m)),
        "n_dof": int(lin["n_free_dof"]), "solver": lin["solver"], "imperfection_m": np.full(nc, np.nan),
    }
    out["axial_force_end"] = out["axial_force_first_order"].copy()
    out["moment_max"] = out["moment_max_first_order"].copy()
    out["u"] = out["u_first_order"].copy()
    A, Iy, Iz = sec_s["A"], sec_s["Iy"], sec_s["Iz"]
    Ke = np.einsum("eji,ejk,ekl->eil", lin["T"], lin["k_local"], lin["T"], optimize=True)
    modes_full = {}
    for c in np.flatnonzero(do_buck):
        kg = _kg(lin, N_el[c], A, Iy, Iz, tr_s)
        KG = assemble_geometric(lin["T"], lin["dofs"], kg, 6 * ns)
        start = None if v0 is None else v0.get(int(c))
        if start is not None and len(start) != 6 * ns:
            start = None
        a, phis = buckling_modes(lin["solve_loads"], KG, n_modes, v0=start)
        out["alpha_cr"][c] = a
        if np.isfinite(a[0]):
            phi = phis[0] / _translations_max_norm(phis[0], nv)
            modes_full[int(c)] = phi
            out["mode"][c] = phi.reshape(ns, 6)[:nv, :3]
            out["mode_energy"][c] = _mode_energy_share(phis, a, lin["dofs"], Ke, parent, m)
    t2 = time.perf_counter()
    for c in np.flatnonzero(do_buck if second_order_forces else np.zeros(nc, bool)):
        a = out["alpha_cr"][c, 0]
        if not (a < first_order_limit):
            continue
        out["second_order"][c] = True
        if not a > 1.0:
            out["axial_force_end"][c] = np.inf
            out["moment_max"][c] = np.inf
            out["converged"][c] = False
            continue
        peak = max(float(np.linalg.norm(modes_full[c].reshape(ns, 6)[:, :3], axis=1).max()), 1e-300)
        phi = modes_full[c].reshape(ns, 6)[:, :3] / peak                     # amplitude e0 at the peak, any node
        amp = _imperfection_amplitude(imperfection_rule, imperfection, peak, modes_full[c], lin, N_el[c], a, sec_s,
                                      sections, parent, m)
        out["imperfection_m"][c] = amp
        # sign: the imperfection points the way the first-order displacements go (the unfavourable side)
        sgn = 1.0 if np.sum(phi * lin["u"][c][:, :3]) >= 0 else -1.0
        Vimp = Vs + sgn * amp * phi
        so = second_order(Vimp, es, sec_s, sup_s, Ps[c], qs[c], N_el[c], tol=second_order_tol, solver=solver,
                          initial_axial_force=pre_s, truss=tr_s)
        out["axial_force_end"][c] = _per_member(so["axial_force_end"], parent, m, "absmax")
        out["moment_max"][c] = _per_member(so["moment_max"], parent, m, "max")
        out["u"][c] = so["u"][:nv]
        out["converged"][c] = so["converged"]
        out["iterations"][c] = so["iterations"]
    t3 = time.perf_counter()
    out["modes_full"] = modes_full
    out.update({"time_linear_s": t1 - t0, "time_buckling_s": t2 - t1, "time_second_order_s": t3 - t2})
    return out


def _sls_second_order(r, V, edges, sec, sup, lc, n_sub, solver) -> None:
    """The SLS combinations' displacements by second-order analysis of the perfect frame (members split into
    ``n_sub`` elements), written into ``r`` (``u``, ``second_order``, ``converged``; u inf where it fails)."""
    nv, m = V.shape[0], edges.shape[0]
    Vs, es, parent = subdivide_frame(V, edges, element_counts(V, edges, n_sub))
    ns = Vs.shape[0]
    sec_s = {k: (np.asarray(v)[parent] if np.ndim(v) == 1 and len(v) == m else v) for k, v in sec.items()
             if k in ("A", "Iy", "Iz", "J", "E", "G")}
    sup_s = np.zeros((ns, 6), bool)
    sup_s[:nv] = sup
    for c in np.flatnonzero(lc["sls"]):
        Ps = np.zeros((ns, 6))
        Ps[:nv] = lc["P"][c]
        qs = lc["q"][c][parent]
        lin = solve_frame(Vs, es, sec_s, sup_s, Ps, qs, solver=solver)
        so = second_order(Vs, es, sec_s, sup_s, Ps, qs, lin["axial_force"][0], solver=solver, max_iter=15)
        ok = so["converged"] and np.isfinite(so["u"]).all()
        r["u"][c] = so["u"][:nv] if ok else np.inf
        r["second_order"][c] = True
        r["converged"][c] = ok


def _mode_energy_share(phis, alpha, dofs, Ke, parent, m):
    """Each member's share of the strain energy phi^T K phi of the buckling modes (largest over the modes with a
    finite alpha_cr): the sensitivity of alpha_cr to the member's stiffness, up to a factor."""
    shares = []
    for j in np.flatnonzero(np.isfinite(alpha)):
        pe = phis[j][dofs]
        e_el = np.einsum("ei,eij,ej->e", pe, Ke, pe)
        shares.append(_per_member(e_el, parent, m, "sum") / max(e_el.sum(), 1e-300))
    return np.max(shares, axis=0)


def _imperfection_amplitude(rule, imperfection, peak, mode_full, lin, N_el, alpha_cr, sec_s, sections, parent, m):
    """The peak translation (m) of the equivalent geometric imperfection in the shape of the mode:
    ``imperfection`` (rule "amplitude"), or EN 1993-1-1 5.3.2(11) (rule "en1993",
    :func:`unique_imperfection_scale`; ``imperfection`` where it gives none)."""
    if rule == "amplitude":
        return imperfection
    if rule != "en1993":
        raise ValueError(f"imperfection_rule must be 'amplitude' or 'en1993', got {rule!r}")
    W = np.asarray(sections["W"], dtype=np.float64)[parent] if np.ndim(sections["W"]) else sections["W"]
    alpha_curve = np.broadcast_to(np.asarray(sections.get("alpha", 0.21), dtype=np.float64), (m,))[parent]
    sc, _, _ = unique_imperfection_scale(mode_full, lin["k_local"], lin["T"], lin["dofs"], N_el, alpha_cr,
                                         sec_s["A"], W, float(sections["f_y"]), alpha_curve,
                                         float(sections.get("gamma_m1", 1.0)), lin["stub"])
    return sc * peak if np.isfinite(sc) else imperfection


def _design_with_cables(V, edges, sec, sup, lc, sizing, cable_edges, *, stability, n_sub, n_modes, e0,
                        first_order_limit, solver, forces, max_slack_rounds: int = 10):
    """Per combination: the frame with the Sizing's tension-only pretensioned cables (``cable_edges``,
    ``cable_area`` m^2, ``cable_E`` Pa, ``cable_pretension_n`` N, ``cable_mass_per_m`` kg/m): analyse, drop
    the cables that go slack (N < 0), re-analyse until none does. Returns frame_stability's dict for the
    members (leading axis nc) and ``{"axial_force" (nc,k), "active" (nc,k)}`` of the cables."""
    from .fem import G_ACC

    nv, m, k = V.shape[0], edges.shape[0], cable_edges.shape[0]
    nc = len(lc["names"])
    uls = lc["uls"]
    A_c = np.broadcast_to(np.asarray(sizing["cable_area"], dtype=np.float64), (k,))
    E_c = float(sizing["cable_E"])
    P0 = np.broadcast_to(np.asarray(sizing["cable_pretension_n"], dtype=np.float64), (k,))
    mpm_c = np.broadcast_to(np.asarray(sizing["cable_mass_per_m"], dtype=np.float64), (k,))
    g_factor = np.array([float(c["factors"].get("G", 0.0)) for c in lc["combinations"]])
    E_t = np.broadcast_to(np.asarray(sec["E"], dtype=np.float64), (m,))
    G_t = np.broadcast_to(np.asarray(sec["G"], dtype=np.float64), (m,))
    out = {"alpha_cr": np.full((nc, n_modes), np.nan), "second_order": np.zeros(nc, bool),
           "converged": np.ones(nc, bool), "iterations": np.zeros(nc, np.int64),
           "axial_force_first_order": np.zeros((nc, m)), "moment_max_first_order": np.zeros((nc, m)),
           "u_first_order": np.zeros((nc, nv, 6)), "mode": np.zeros((nc, nv, 3)), "mode_energy": np.zeros((nc, m)),
           "axial_force_end": np.zeros((nc, m)), "moment_max": np.zeros((nc, m)), "u": np.zeros((nc, nv, 6)),
           "modes_full": {}, "n_dof": 0, "solver": "", "time_linear_s": 0.0, "time_buckling_s": 0.0,
           "time_second_order_s": 0.0}
    cab = {"axial_force": np.zeros((nc, k)), "active": np.ones((nc, k), bool), "mode_energy": np.zeros((nc, k))}
    for c in range(nc):
        active = np.ones(k, bool)
        slack_first_order = True
        for _ in range(max_slack_rounds):
            used = active.copy()
            ce = cable_edges[active]
            ka = len(ce)
            e_all = np.vstack([edges, ce])
            s_all = {"A": np.r_[sec["A"], A_c[active]], "Iy": np.r_[sec["Iy"], np.zeros(ka)],
                     "Iz": np.r_[sec["Iz"], np.zeros(ka)], "J": np.r_[sec["J"], np.zeros(ka)],
                     "E": np.r_[E_t, np.full(ka, E_c)], "G": np.r_[G_t, np.full(ka, E_c / 2.6)]}
            q_all = np.zeros((1, m + ka, 3))
            q_all[0, :m] = lc["q"][c]
            # cable self-weight lumped to its end nodes (a cable carries no transverse load by bending)
            Pc = lc["P"][c].copy()
            w_half = 0.5 * g_factor[c] * mpm_c[active] * G_ACC * np.linalg.norm(V[ce[:, 1]] - V[ce[:, 0]], axis=1)
            np.add.at(Pc[:, 2], ce[:, 0], -w_half)
            np.add.at(Pc[:, 2], ce[:, 1], -w_half)
            analysed = bool(stability) and (bool(uls[c]) or bool(forces))
            # the slack set from first-order analyses (cheap), then one full analysis with it (and more
            # rounds if cables go slack under the second-order forces)
            full = not slack_first_order
            r = frame_stability(V, e_all, s_all, sup, Pc[None], q_all, uls=[analysed and full],
                                n_sub=n_sub if (stability and full) else 1, n_modes=n_modes,
                                imperfection=e0 if uls[c] else 0.0, first_order_limit=first_order_limit,
                                solver=solver, second_order_forces=bool(forces),
                                truss=np.r_[np.zeros(m, bool), np.ones(ka, bool)],
                                prestress=np.r_[np.zeros(m), P0[active]])
            Nc = r["axial_force_end"][0, m:]
            slack = np.isfinite(Nc) & (Nc < 0)
            if not slack.any():
                if full or not analysed:
                    break
                slack_first_order = False
                continue
            idx_active = np.flatnonzero(active)
            active[idx_active[slack]] = False
        for key in ("alpha_cr", "second_order", "converged", "iterations", "mode", "u_first_order", "u"):
            out[key][c] = r[key][0]
        for key in ("axial_force_first_order", "moment_max_first_order", "mode_energy", "axial_force_end",
                    "moment_max"):
            out[key][c] = r[key][0, :m]
        Nfull = np.zeros(k)
        Nfull[used] = r["axial_force_end"][0, m:]      # negative where the slack rounds ran out
        cab["axial_force"][c] = Nfull
        cab["mode_energy"][c, used] = r["mode_energy"][0, m:]
        cab["active"][c] = used
        out["n_dof"] = max(out["n_dof"], r["n_dof"])
        out["solver"] = r["solver"]
        for key in ("time_linear_s", "time_buckling_s", "time_second_order_s"):
            out[key] += r[key]
    if not stability:
        out["alpha_cr"][:] = np.nan
    return out, cab


def design_check(structure: dict, sizing: dict, *, support_condition: str = "pinned", combinations=None,
                 load_cases=None, gamma_g: float = 1.35, gamma_q: float = 1.5, patterns: bool = True,
                 permanent_area_load=None, panel_load_source: str = "area_load",
                 displacement_limit_ratio: float = 300.0, span=None, stability: bool = True, n_sub: int = 2,
                 n_modes: int = 3,
                 imperfection_ratio: float = 300.0, first_order_limit: float = 10.0, solver: str = "auto",
                 v0=None, forces: bool = True, buckling_for=None, imperfection_rule: str = "span_ratio") -> dict:
    """EN 1990 combinations, linear buckling, second-order forces and EC3 member checks of a sized
    Structure (docs/structural.md).

    Loads: :func:`nodes.loads.load_combinations` (default: 5 ULS combinations, 1 SLS). With
    ``stability``: per ULS combination the elastic critical load factor (members split in ``n_sub``),
    and where ``alpha_cr < first_order_limit`` the second-order forces on the geometry with an
    equivalent imperfection in the combination's first mode, amplitude ``span / imperfection_ratio``
    (EN 1993-1-1 5.2.1(3), 5.3.2(11) with a documented amplitude), or with ``imperfection_rule="en1993"``
    the unique imperfection of 5.3.2(11) (:func:`unique_imperfection_scale`; not with bracing cables, which
    keep the span ratio). Member checks
    (:func:`nodes.sections.member_utilization`, buckling length = the Sizing's, default the member length)
    on those forces. SLS: largest displacement of the SLS combinations (second-order where their
    alpha_cr < first_order_limit, with no imperfection) against ``span / displacement_limit_ratio``.
    The SLS combinations get no eigen analysis: with ``stability`` their displacements are always the
    second-order ones (perfect geometry; ``inf`` when the iteration does not converge: alpha_cr <= 1).
    ``v0``: start vectors of the eigen solver (the ``modes_full`` a previous call returned);
    ``forces=False``: buckling only (no second-order analyses; forces and displacements first-order);
    ``buckling_for`` (nc,) bool: analyse only these combinations' buckling (the others: nan), with ``forces=False``.

    Returns ``combination_names``, ``combination_types``, ``uls`` (nc,) bool, ``alpha_cr`` (nc, n_modes)
    (nan for SLS combinations and without stability), ``utilization_combinations`` (nc, m) (nan for SLS),
    ``utilization`` (m,) ULS envelope, ``governing_combination`` (m,), ``axial_force_governing`` (m,),
    ``moment_governing`` (m,), ``utilization_first_order`` (m,) (first-order forces, all ULS),
    ``max_displacement``, ``displacement_limit``, ``sls_ratio``, ``combination_max_displacement`` (nc,),
    ``buckling_mode`` (nv,3), ``buckling_alpha_cr``, ``buckling_combination``, ``mode_energy`` (m,) (of the
    buckling combination), ``mode_energy_combinations`` (nc, m) (zero where not analysed),
    ``second_order`` (nc,) bool, ``imperfection_m``, ``split_source``, ``sections``, ``time_*_s``.
    """
    from .fem import default_span, frame_sections, support_dofs
    from .loads import load_combinations
    from .sections import member_utilization

    V = np.asarray(structure["V"], dtype=np.float64)
    edges = np.asarray(structure["edges"], dtype=np.int64)
    nv, m = V.shape[0], edges.shape[0]
    L = np.linalg.norm(V[edges[:, 1]] - V[edges[:, 0]], axis=1)
    sec = frame_sections(sizing, L)
    lc = load_combinations(structure, sec["mass_per_m"], combinations=combinations, load_cases=load_cases,
                           gamma_g=gamma_g, gamma_q=gamma_q, patterns=patterns,
                           permanent_area_load=permanent_area_load, panel_load_source=panel_load_source)
    span_v = default_span(V) if span is None else float(span)
    e0 = span_v / float(imperfection_ratio) if imperfection_ratio else 0.0
    sup = support_dofs(structure, support_condition)
    uls, sls = lc["uls"], lc["sls"]
    nc = len(uls)
    cable_edges = np.asarray(sizing.get("cable_edges", np.zeros((0, 2))), dtype=np.int64).reshape(-1, 2)
    if len(cable_edges):
        r, cab = _design_with_cables(V, edges, sec, sup, lc, sizing, cable_edges, stability=stability, n_sub=n_sub,
                                     n_modes=n_modes, e0=e0, first_order_limit=first_order_limit, solver=solver,
                                     forces=forces)
    else:
        cab = None
        if imperfection_rule not in ("span_ratio", "en1993"):
            raise ValueError(f"imperfection_rule must be 'span_ratio' or 'en1993', got {imperfection_rule!r}")
        r = frame_stability(V, edges, sec, sup, lc["P"], lc["q"], uls=uls, n_sub=n_sub if stability else 1,
                            n_modes=n_modes, imperfection=e0, first_order_limit=first_order_limit, solver=solver,
                            imperfection_rule="en1993" if imperfection_rule == "en1993" else "amplitude",
                            buckling_for=(None if forces or buckling_for is None else buckling_for) if stability
                            else np.zeros(nc, bool), v0=v0, second_order_forces=forces)
        if stability and forces and sls.any():
            _sls_second_order(r, V, edges, sec, sup, lc, n_sub, solver)
    kw = {"E": sec["E"], "f_y": sec["f_y"], "alpha": sec["alpha"][None], "gamma_m0": sec["gamma_m0"],
          "gamma_m1": sec["gamma_m1"], "c_m": sec["c_m"]}
    args = (sec["A"][None], sec["W"][None], sec["i"][None], sec["L_cr"][None], sec["class"][None])
    with np.errstate(invalid="ignore"):
        util = member_utilization(r["axial_force_end"], r["moment_max"], *args, **kw)
        util_1 = member_utilization(r["axial_force_first_order"], r["moment_max_first_order"], *args, **kw)
    util = np.where(np.isnan(util), np.inf, util)
    util[~uls] = np.nan
    util_1[~uls] = np.nan
    uls_idx = np.flatnonzero(uls)
    gov = uls_idx[np.argmax(util[uls_idx], axis=0)]
    cols = np.arange(m)
    disp = np.linalg.norm(r["u"][..., :3], axis=2).max(axis=1)          # (nc,)
    disp_lim = span_v / float(displacement_limit_ratio)
    max_disp = float(disp[sls].max()) if sls.any() else float("nan")
    alpha1 = r["alpha_cr"][:, 0]
    a_uls = np.where(uls, alpha1, np.nan)
    if stability and np.isfinite(a_uls[uls]).any():
        cb = int(uls_idx[np.nanargmin(a_uls[uls_idx])])
        mode, a_b, energy = r["mode"][cb], float(alpha1[cb]), r["mode_energy"][cb]
    else:
        cb, mode, a_b, energy = -1, np.zeros((nv, 3)), float("inf"), np.zeros(m)
    return {
        "combination_names": lc["names"], "combination_types": lc["types"], "uls": uls, "sls": sls,
        "alpha_cr": r["alpha_cr"], "utilization_combinations": util, "utilization": util[uls_idx].max(axis=0),
        "governing_combination": gov.astype(np.int64), "axial_force_governing": r["axial_force_end"][gov, cols],
        "moment_governing": r["moment_max"][gov, cols], "axial_force_combinations": r["axial_force_end"],
        "moment_combinations": r["moment_max"], "utilization_first_order": util_1[uls_idx].max(axis=0),
        "max_displacement": max_disp, "displacement_limit": disp_lim,
        "sls_ratio": max_disp / disp_lim if disp_lim > 0 else float("nan"),
        "combination_max_displacement": disp, "buckling_mode": mode, "buckling_alpha_cr": a_b,
        "buckling_combination": cb, "mode_energy": energy, "mode_energy_combinations": r["mode_energy"],
        "second_order": r["second_order"],
        "second_order_converged": r["converged"],
        "imperfection_m": (float(np.nanmax(r["imperfection_m"]))
                           if np.isfinite(r.get("imperfection_m", [np.nan])).any() else e0),
        "imperfection_combinations": r.get("imperfection_m"), "split_source": lc["basic"]["split_source"],
        "sections": sec, "member_length": L, "n_dof": r["n_dof"], "combinations": lc["combinations"],
        "time_linear_s": r["time_linear_s"], "time_buckling_s": r["time_buckling_s"],
        "time_second_order_s": r["time_second_order_s"], "modes_full": r["modes_full"],
        "cable_axial_force": None if cab is None else cab["axial_force"],
        "cable_active": None if cab is None else cab["active"],
        "cable_mode_energy": None if cab is None or cb < 0 else cab["mode_energy"][cb],
        "cable_utilization": None if cab is None else (
            cab["axial_force"][uls].max(axis=0) / np.asarray(sizing["cable_resistance_n"], dtype=np.float64)),
    }
