"""FEMCheck: linear-elastic 3D frame analysis with rigid joints (paper section 3.3 step 3, section 5
"Verification of results": more than 90% of the elastic energy in the basic load case is axial).

The element is the 12-degree-of-freedom Euler-Bernoulli beam (no shear deformation, as PyNite's).
Degrees of freedom per vertex, in this order: ``ux, uy, uz, rx, ry, rz`` (global axes).

Local axes (consistent for every member orientation):

* ``e_x = (V_j - V_i) / L``;
* reference vector ``r = +Z``, or ``r = +X`` for a vertical member (horizontal projection of ``e_x``
  shorter than 1e-9 L);
* ``e_y = normalize(r x e_x)`` (horizontal for non-vertical members), ``e_z = e_x x e_y`` (points
  "up": ``e_z . Z >= 0``). A member along +X has ``e_y = +Y``, ``e_z = +Z``.

``I_y`` (bending about e_y, deflection along e_z) and ``I_z`` (about e_z, deflection along e_y) are the
two second moments; for the circular hollow sections used here they are equal.

Loads: nodal forces/moments, and per-member uniform distributed loads (global vector, N/m; the
self-weight of a member is ``mass_per_m * g`` in -Z). Distributed loads are applied as *consistent*
element loads (fixed-end forces): for a uniform load the nodal solution of the EB element is then exact,
and member end forces include the fixed-end reactions.

Energy split (exact): with ``u_l = T u_e`` the element's strain energy ``1/2 u_l^T k u_l`` is the sum of
three decoupled blocks, axial ``1/2 EA/L (u_xj - u_xi)^2``, torsion ``1/2 GJ/L (r_xj - r_xi)^2`` and
bending (the two 4x4 blocks). A distributed load adds the energy of the clamped-clamped member under
that load, which is orthogonal to the nodal part: ``q_x^2 L^3 / (24 EA)`` (axial) and
``q_y^2 L^5 / (1440 E I_z) + q_z^2 L^5 / (1440 E I_y)`` (bending). The sum equals the external work
``1/2 (F^T u + integral q . w)`` (tests check it to 1e-10).

Solver: the stiffness on the free DOFs is Jacobi-scaled (unit diagonal) and factorized by CHOLMOD
(scikit-sparse) when importable, else by SuperLU in symmetric mode; one factorization serves every load
case. A pivot below 1e-11 (relative) or a failed Cholesky means a mechanism: the unrestrained vertices are
found by inverse iteration on the regularized matrix and named in :class:`MechanismError`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output
from nodegraph.options import option
from nodes.geometry.mesh import polygon_areas as face_areas

from . import records  # noqa: F401  (registers the record port types)
from .sections import bending_modulus, chs_properties, member_utilization, section_class

__all__ = [
    "DEFAULT_LOAD_CASES",
    "G_ACC",
    "FEMCheck",
    "LoadCaseError",
    "MechanismError",
    "assemble_frame",
    "default_span",
    "factor_free",
    "member_forces",
    "face_areas",
    "frame_check",
    "frame_sections",
    "load_vector",
    "local_stiffness",
    "member_axes",
    "plan_area",
    "solve_frame",
    "DESIGN_OPTION_SPECS",
    "FEMCheckOptions",
    "design_kwargs",
    "design_option",
    "structure_load_cases",
    "support_dofs",
    "vertex_area_loads",
]

G_ACC = 9.81  #: m/s^2, gravity used for self-weight
PIVOT_TOL = 1e-11

#: the standard load case: self-weight of the members plus the structure's area load (paper Fig. 8)
DEFAULT_LOAD_CASES = [{"name": "dead", "self_weight": 1.0, "area_load": 1.0}]


class LoadCaseError(ValueError):
    """A malformed load case (param ``load_cases``) or ``panel_load_source``."""


class MechanismError(RuntimeError):
    """The stiffness matrix is singular: the structure (with its supports) is a mechanism.
    ``vertices`` lists the vertex indices that move in the mechanism mode(s)."""

    def __init__(self, message: str, vertices: np.ndarray):
        super().__init__(message)
        self.vertices = np.asarray(vertices, dtype=np.int64)


# ------------------------------------------------------------------------------------------------
# element
# ------------------------------------------------------------------------------------------------
def member_axes(V: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lengths ``L`` (m,) and local axes ``R`` (m,3,3), rows ``e_x, e_y, e_z`` in global coordinates
    (convention in the module docstring)."""
    d = V[edges[:, 1]] - V[edges[:, 0]]
    L = np.linalg.norm(d, axis=1)
    if np.any(L <= 0):
        bad = np.flatnonzero(L <= 0)
        raise ValueError(f"members of zero length: {bad[:10].tolist()}")
    ex = d / L[:, None]
    vertical = np.hypot(ex[:, 0], ex[:, 1]) < 1e-9
    r = np.zeros_like(ex)
    r[:, 2] = 1.0
    r[vertical] = (1.0, 0.0, 0.0)
    ey = np.cross(r, ex)
    ey /= np.linalg.norm(ey, axis=1)[:, None]
    ez = np.cross(ex, ey)
    return L, np.stack([ex, ey, ez], axis=1)


def local_stiffness(L, A, Iy, Iz, J, E, G) -> np.ndarray:
    """Local 12x12 Euler-Bernoulli stiffness matrices (m,12,12), DOF order u, v, w, rx, ry, rz per end."""
    L, A, Iy, Iz, J = (np.asarray(x, dtype=np.float64) for x in (L, A, Iy, Iz, J))
    m = L.shape[0]
    E = np.broadcast_to(np.asarray(E, dtype=np.float64), (m,))
    G = np.broadcast_to(np.asarray(G, dtype=np.float64), (m,))
    k = np.zeros((m, 12, 12))
    ea = E * A / L
    gj = G * J / L
    for a, b, s in ((0, 6, ea), (3, 9, gj)):
        k[:, a, a] = s
        k[:, b, b] = s
        k[:, a, b] = -s
        k[:, b, a] = -s
    L2 = L * L
    # bending in the local x-y plane (v, rz): I_z ; in the x-z plane (w, ry): I_y with ry = -dw/dx
    for idx, EI, sgn in (((1, 5, 7, 11), E * Iz, 1.0), ((2, 4, 8, 10), E * Iy, -1.0)):
        c = EI / (L2 * L)
        kb = np.array([[12, 6, -12, 6], [6, 4, -6, 2], [-12, -6, 12, -6], [6, 2, -6, 4]], dtype=np.float64)
        # scale rows/cols of rotations by L (and the sign for the x-z plane)
        sc = np.stack([np.ones(m), sgn * L, np.ones(m), sgn * L], axis=1)
        blk = c[:, None, None] * kb[None] * sc[:, :, None] * sc[:, None, :]
        ii = np.array(idx)
        k[:, ii[:, None], ii[None, :]] = blk
    return k


def _transform(R: np.ndarray) -> np.ndarray:
    m = R.shape[0]
    T = np.zeros((m, 12, 12))
    for b in range(4):
        T[:, 3 * b:3 * b + 3, 3 * b:3 * b + 3] = R
    return T


def _equivalent_loads_local(L, q_local) -> np.ndarray:
    """Consistent nodal loads (nc,m,12) of uniform local loads q_local (nc,m,3) (N/m)."""
    qx, qy, qz = q_local[..., 0], q_local[..., 1], q_local[..., 2]
    h = L / 2.0
    w = L * L / 12.0
    z = np.zeros_like(qx)
    return np.stack([qx * h, qy * h, qz * h, z, -qz * w, qy * w, qx * h, qy * h, qz * h, z, qz * w, -qy * w], axis=-1)


def prestress_loads_local(P0, nc: int, m: int) -> np.ndarray:
    """Consistent local nodal loads (nc,m,12) of an initial axial force P0 (N, tension positive):
    ``+P0`` on u_i and ``-P0`` on u_j (the held member pulls its end nodes together)."""
    P0 = np.broadcast_to(np.asarray(P0, dtype=np.float64).reshape(-1, m), (nc, m))
    f = np.zeros((nc, m, 12))
    f[..., 0] = P0
    f[..., 6] = -P0
    return f


def _scatter(dofs: np.ndarray, f: np.ndarray, n: int) -> np.ndarray:
    """Sum element vectors f (nc,m,12) into global vectors (nc,n) by their DOFs (m,12)."""
    nc = f.shape[0]
    idx = (np.arange(nc)[:, None] * n + dofs.ravel()[None, :]).ravel()
    return np.bincount(idx, weights=f.reshape(-1), minlength=nc * n).reshape(nc, n)


def load_vector(V, edges, loads, member_loads=None) -> np.ndarray:
    """Global load vectors (nc, 6 nv): nodal loads plus the consistent nodal loads of uniform member loads
    (global axes, N/m), i.e. the right-hand side F of K u = F used by :func:`solve_frame`."""
    V = np.asarray(V, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64)
    nv, m = V.shape[0], edges.shape[0]
    P = np.asarray(loads, dtype=np.float64).reshape(-1, nv * 6)
    if member_loads is None:
        return P.copy()
    q = np.broadcast_to(np.asarray(member_loads, dtype=np.float64).reshape(-1, m, 3), (P.shape[0], m, 3))
    L, R = member_axes(V, edges)
    f_loc = _equivalent_loads_local(L, np.einsum("eab,ceb->cea", R, q))
    f_glob = np.einsum("eji,cej->cei", _transform(R), f_loc)
    dofs = (6 * edges[:, :, None] + np.arange(6)[None, None, :]).reshape(-1, 12)
    return P + _scatter(dofs, f_glob, 6 * nv)


#: members shorter than this fraction of the frame's median member length are stubs (degenerate members a
#: planarization left, e.g. collapsed to 1e-10 of the edge length): modelled as rigid links (:func:`stub_stiffness`)
STUB_REL = 1e-2


def stub_mask(L) -> np.ndarray:
    """(m,) bool: the members shorter than ``STUB_REL`` x the median member length."""
    L = np.asarray(L, dtype=np.float64)
    return L < STUB_REL * float(np.median(L)) if L.size else np.zeros(0, bool)


def stub_stiffness(L, L_ref, A, Iy, Iz, J, E, G) -> np.ndarray:
    """Local matrices (k,12,12) of stubs as rigid links by penalty: ``C^T diag(kappa) C`` with the six
    constraints of a rigid link of length L along local x, ``u_j - u_i``, ``v_j - v_i - L (rz_i + rz_j)/2``,
    ``w_j - w_i + L (ry_i + ry_j)/2`` and ``r_j - r_i`` (its null space: the exact rigid motions of the two
    ends, so no spurious relative motion), ``kappa`` the axial, shear (12 EI/L^3) and rotational (4 EI/L,
    GJ/L) stiffness of a member of length ``L_ref`` with the stub's section: far stiffer than the
    neighbouring members (L_ref = STUB_REL/10 x the median length) without the stub's own 12 EI/L^3 ~ 1e30
    times theirs, which made the scaled matrix numerically singular."""
    L, Lr, A, Iy, Iz, J = (np.asarray(x, dtype=np.float64) for x in (L, L_ref, A, Iy, Iz, J))
    k = L.shape[0]
    E = np.broadcast_to(np.asarray(E, dtype=np.float64), (k,))
    G = np.broadcast_to(np.asarray(G, dtype=np.float64), (k,))
    C = np.zeros((k, 6, 12))
    for r in range(6):
        C[:, r, r] = -1.0
        C[:, r, 6 + r] = 1.0
    C[:, 1, 5] = C[:, 1, 11] = -0.5 * L
    C[:, 2, 4] = C[:, 2, 10] = 0.5 * L
    Imax = np.maximum(Iy, Iz)
    kap = np.stack([E * A / Lr, 12 * E * Iz / Lr**3, 12 * E * Iy / Lr**3, G * J / Lr, 4 * E * Iy / Lr,
                    4 * E * Iz / Lr], axis=1)
    kap[:, 1:3] = np.minimum(kap[:, 1:3], (E * A / Lr)[:, None])       # never stiffer than axially
    del Imax
    return np.einsum("kri,kr,krj->kij", C, kap, C)


def assemble_frame(V, edges, sections: dict) -> dict:
    """Element matrices and the global stiffness (6 nv x 6 nv, csc) of a rigid-jointed frame.

    ``sections``: ``A, Iy, Iz, J`` (m,) arrays (m^2, m^4) and ``E, G`` (Pa, scalar or (m,)).
    Returns ``{"K", "k_local", "T", "L", "stub", "R", "dofs"}``; ``stub`` (m,) bool the members modelled
    as rigid links (:func:`stub_mask`, :func:`stub_stiffness`).
    """
    V = np.asarray(V, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64)
    L, R = member_axes(V, edges)
    stub = stub_mask(L)
    k = local_stiffness(np.where(stub, 1.0, L), sections["A"], sections["Iy"], sections["Iz"], sections["J"],
                        sections["E"], sections["G"])
    if stub.any():
        m = len(L)
        sec = {x: np.broadcast_to(np.asarray(sections[x], dtype=np.float64), (m,))[stub]
               for x in ("A", "Iy", "Iz", "J", "E", "G")}
        k[stub] = stub_stiffness(L[stub], 0.1 * STUB_REL * float(np.median(L)), sec["A"], sec["Iy"], sec["Iz"],
                                 sec["J"], sec["E"], sec["G"])
    T = _transform(R)
    Ke = np.einsum("eji,ejk,ekl->eil", T, k, T, optimize=True)
    dofs = (6 * edges[:, :, None] + np.arange(6)[None, None, :]).reshape(-1, 12)
    rows = np.broadcast_to(dofs[:, :, None], Ke.shape).ravel()
    cols = np.broadcast_to(dofs[:, None, :], Ke.shape).ravel()
    n = 6 * V.shape[0]
    K = sp.csc_matrix((Ke.ravel(), (rows, cols)), shape=(n, n))
    K.sum_duplicates()
    return {"K": K, "Ke": Ke, "k_local": k, "T": T, "L": L, "stub": stub, "R": R, "dofs": dofs}


# ------------------------------------------------------------------------------------------------
# solve
# ------------------------------------------------------------------------------------------------
class _Singular(Exception):
    pass


def _cholmod():
    try:
        from sksparse import cholmod
    except ImportError:
        return None
    return cholmod


def _factor(Ks: sp.csc_matrix, solver: str):
    """Factorize the Jacobi-scaled SPD matrix; return (solve function, solver name). Raises _Singular."""
    cm = _cholmod() if solver in ("auto", "cholmod") else None
    if solver == "cholmod" and cm is None:
        raise ImportError("solver 'cholmod' needs scikit-sparse==0.4.16; use 'auto' or 'splu'")
    if cm is not None:
        try:
            f = cm.cholesky(Ks)
        except cm.CholmodNotPositiveDefiniteError:
            raise _Singular() from None
        d = f.D()
        if not np.all(np.isfinite(d)) or d.min() < PIVOT_TOL * max(d.max(), 1.0):
            raise _Singular()
        return f, "cholmod"
    try:
        lu = spla.splu(Ks, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError:  # "Factor is exactly singular"
        raise _Singular() from None
    dd = lu.U.diagonal()
    du = np.abs(dd)
    if not np.all(np.isfinite(du)) or du.min() < PIVOT_TOL * max(du.max(), 1.0):
        raise _Singular()
    if np.any(dd < 0):  # symmetric pivoting on the diagonal: U's diagonal is D of L D L^T (inertia)
        raise _Singular()
    return lu.solve, "splu"


def _mechanism_vertices(Ks: sp.csc_matrix, free: np.ndarray, solver: str) -> np.ndarray:
    """Vertices moving in the near-null space of Ks: two steps of inverse iteration on Ks + eps I."""
    n = Ks.shape[0]
    reg = (Ks + 1e-9 * sp.identity(n, format="csc")).tocsc()
    solve, _ = _factor(reg, solver)
    y = np.random.default_rng(0).standard_normal(n)
    for _ in range(2):
        y = solve(y)
        y /= np.abs(y).max()
    score = np.abs(y)
    dof = free[score > 1e-2]
    return np.unique(dof // 6)


def factor_free(K: sp.spmatrix, free: np.ndarray, solver: str = "auto", diagnose: bool = True):
    """Factorize the stiffness ``K`` (n x n) on the ``free`` DOFs (Jacobi-scaled, :func:`_factor`).

    Returns ``(solve_loads, solver_name)``; ``solve_loads(F)`` maps global load vectors (k, n) to
    displacements (k, n) (zero on the restrained DOFs); ``solve_loads.free``, ``.scale`` (the Jacobi
    scaling s, K_s = S K_ff S) and ``.solve_scaled`` (the raw solve with K_s) are attached for reuse
    (e.g. as the inverse operator of a shift-invert eigen solve). Raises :class:`MechanismError` when
    ``K`` is singular or not positive definite (naming the moving vertices if ``diagnose``).
    """
    n = K.shape[0]
    Kf = K[free][:, free].tocsc()
    diag = Kf.diagonal()
    if np.any(diag <= 0):
        bad = np.unique(free[diag <= 0] // 6)
        raise MechanismError(f"unrestrained degrees of freedom with no stiffness at vertices {bad[:20].tolist()}", bad)
    s = 1.0 / np.sqrt(diag)
    Ks = sp.csc_matrix(Kf.multiply(s[:, None]).multiply(s[None, :]))
    if len(free) == 0:
        def solve(b):
            return b
        used_solver = "none"
    else:
        try:
            solve, used_solver = _factor(Ks, solver)
        except _Singular:
            if not diagnose:
                raise MechanismError("the matrix is singular or not positive definite", np.zeros(0)) from None
            verts = _mechanism_vertices(Ks, free, solver)
            raise MechanismError(
                f"the frame is a mechanism (singular stiffness); unrestrained vertices: {verts[:30].tolist()}"
                + (" ..." if verts.size > 30 else "") + " - add supports or members", verts) from None

    def solve_loads(Fg: np.ndarray) -> np.ndarray:
        """Displacements (k, n) for global load vectors Fg (k, n) with the same factorization."""
        Fg = np.atleast_2d(Fg)
        yk = np.asarray(solve((Fg[:, free] * s[None, :]).T)).reshape(len(free), Fg.shape[0])
        Uk = np.zeros((Fg.shape[0], n))
        Uk[:, free] = (yk * s[:, None]).T
        return Uk

    solve_loads.free = free
    solve_loads.scale = s
    solve_loads.solve_scaled = solve
    solve_loads.Ks = Ks
    return solve_loads, used_solver


def member_forces(k_el, T, dofs, U, f_eq_loc, q_loc, L, samples: int = 21):
    """Member end forces and the force resultants along the members from displacements.

    ``k_el`` (m,12,12) local element matrices (K, or K + K_G for a second-order analysis), ``T``
    (m,12,12), ``dofs`` (m,12), ``U`` (nc, 6 nv) displacements, ``f_eq_loc`` (nc,m,12) consistent loads,
    ``q_loc`` (nc,m,3) local uniform loads (N/m). Returns ``(f_loc, N_i, N_j, N_end, M_max)``: local end
    forces on the member (nc,m,12), the axial force at both ends and the end value of larger magnitude
    (tension positive), and the largest resultant bending moment sqrt(My^2 + Mz^2) at ``samples``
    points (exact at the ends). Along the member N(x) = -f0 - qx x, My(x) = -(f4 + x f2 + qz x^2/2),
    Mz(x) = -(f5 - x f1 - qy x^2/2) (first-order equilibrium of the element)."""
    with np.errstate(over="ignore", invalid="ignore"):  # inf displacements (no second-order equilibrium)
        ul = np.einsum("eij,cej->cei", T, U[:, dofs])
        f_loc = np.einsum("eij,cej->cei", k_el, ul) - f_eq_loc
    return force_resultants(f_loc, q_loc, L, samples)


def force_resultants(f_loc, q_loc, L, samples: int = 21):
    """``(f_loc, N_i, N_j, N_end, M_max)`` of :func:`member_forces` from given local end forces (nc,m,12)."""
    with np.errstate(over="ignore", invalid="ignore"):
        N_i, N_j = -f_loc[..., 0], f_loc[..., 6]
        N_end = np.where(np.abs(N_j) > np.abs(N_i), N_j, N_i)
        xs = np.linspace(0.0, 1.0, samples)[:, None, None] * L[None, None, :]
        My = -(f_loc[..., 4][None] + xs * f_loc[..., 2][None] + 0.5 * q_loc[..., 2][None] * xs**2)
        Mz = -(f_loc[..., 5][None] - xs * f_loc[..., 1][None] - 0.5 * q_loc[..., 1][None] * xs**2)
        M_max = np.sqrt(My**2 + Mz**2).max(axis=0)
    return f_loc, N_i, N_j, N_end, M_max


def solve_frame(V, edges, sections: dict, supports, loads, member_loads=None, solver: str = "auto",
                initial_axial_force=None) -> dict:
    """Linear static analysis of a rigid-jointed 3D frame (module docstring: element, axes, energy).

    ``initial_axial_force`` (m,) or (nc,m) N: a prestress of the members (e.g. pretensioned cables): the
    force a member would have with its ends held, applied as the consistent loads ``+P0 e_x`` at node i and
    ``-P0 e_x`` at node j; the member forces then include it (``N = P0 + EA/L elongation``).

    V (nv,3) m; edges (m,2); sections as in :func:`assemble_frame`; supports (nv,6) bool, True = DOF
    restrained (zero displacement); loads (nv,6) or (nc,nv,6) nodal forces/moments (N, N*m);
    member_loads (m,3) or (nc,m,3) uniform distributed loads in global axes (N/m), consistent.
    Vertices used by no member are left out (they must carry no load).

    Returns (always with a leading load-case axis nc):

    * ``u`` (nc,nv,6): displacements (m) and rotations (rad);
    * ``end_forces`` (nc,m,12): local end forces/moments acting on the member at i then j (N, N*m),
      fixed-end forces included; ``end_forces_global`` the same in global axes;
    * ``reactions`` (nc,nv,6): support reactions (zero where free, up to round-off);
    * ``axial_force`` (nc,m): N at mid-member, tension positive; ``axial_force_end`` (nc,m): the end value
      of larger magnitude (signed); ``moment_max`` (nc,m): largest resultant bending moment
      sqrt(My^2 + Mz^2) along the member (21 samples, exact at the ends);
    * ``energy`` (nc,m,3): axial, bending, torsion strain energy per member (J);
      ``axial_energy_fraction`` (nc,): sum axial / sum total; ``work`` (nc,): 1/2 external work;
    * ``L``, ``R`` (member lengths and axes), ``n_free_dof``, ``solver``, ``time_assemble_s``, ``time_solve_s``;
    * ``solve_loads(F)``: solves further load vectors (k, 6 nv) with the same factorization (adjoint loads),
      ``k_local``, ``T``, ``dofs`` (element matrices and DOF map).

    Raises :class:`MechanismError` (with ``vertices``) when the stiffness is singular.
    """
    t0 = time.perf_counter()
    V = np.asarray(V, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64)
    nv, m = V.shape[0], edges.shape[0]
    P = np.asarray(loads, dtype=np.float64)
    single = P.ndim == 2
    P = P.reshape(-1, nv, 6)
    nc = P.shape[0]
    q = np.zeros((nc, m, 3)) if member_loads is None else np.broadcast_to(
        np.asarray(member_loads, dtype=np.float64).reshape(-1, m, 3), (nc, m, 3))

    asm = assemble_frame(V, edges, sections)
    L, R, T, k, dofs = asm["L"], asm["R"], asm["T"], asm["k_local"], asm["dofs"]
    q_loc = np.einsum("eab,ceb->cea", R, q)
    f_eq_loc = _equivalent_loads_local(L, q_loc)                      # (nc,m,12)
    if initial_axial_force is not None:
        f_eq_loc = f_eq_loc + prestress_loads_local(initial_axial_force, nc, m)
    f_eq_glob = np.einsum("eji,cej->cei", T, f_eq_loc)                 # T^T f
    F = P.reshape(nc, -1) + _scatter(dofs, f_eq_glob, 6 * nv)
    restrained = _restrained_dofs(edges, supports, P)
    free = np.flatnonzero(~restrained.ravel())
    t1 = time.perf_counter()
    solve_loads, used_solver = factor_free(asm["K"], free, solver)
    U = solve_loads(F)
    t2 = time.perf_counter()

    f_loc, N_i, N_j, N_end, M_max = member_forces(k, T, dofs, U, f_eq_loc, q_loc, L)
    ul = np.einsum("eij,cej->cei", T, U[:, dofs])
    f_glob = np.einsum("eji,cej->cei", T, f_loc)
    reactions = (_scatter(dofs, f_glob, 6 * nv) - P.reshape(nc, -1)).reshape(nc, nv, 6)
    reactions[np.broadcast_to(~restrained[None], reactions.shape)] = 0.0

    energy, frac, work = _energy_split(sections, k, ul, q_loc, L, P.reshape(nc, -1), U, f_eq_loc)
    t3 = time.perf_counter()
    out = {
        "u": U.reshape(nc, nv, 6), "end_forces": f_loc, "end_forces_global": f_glob, "reactions": reactions,
        "axial_force": 0.5 * (N_i + N_j), "axial_force_end": N_end, "moment_max": M_max,
        "energy": energy, "axial_energy_fraction": frac, "work": work, "L": L, "stub": asm["stub"], "R": R,
        "n_free_dof": len(free), "solver": used_solver, "solve_loads": solve_loads, "k_local": k, "T": T,
        "dofs": dofs, "K": asm["K"], "free": free, "F": F, "q_local": q_loc, "f_eq_local": f_eq_loc,
        "time_assemble_s": t1 - t0, "time_solve_s": t2 - t1, "time_post_s": t3 - t2,
    }
    out["single_case"] = single
    return out


def _restrained_dofs(edges, supports, P) -> np.ndarray:
    """(nv,6) bool: the supported DOFs and every DOF of the vertices no member uses (which must carry no
    load ``P`` (nc,nv,6): else :class:`MechanismError`)."""
    nv = P.shape[1]
    supports = np.asarray(supports, dtype=bool).reshape(nv, 6)
    used = np.zeros(nv, dtype=bool)
    used[edges.ravel()] = True
    if np.any(~used):
        loaded = np.flatnonzero(~used & np.any(P != 0, axis=(0, 2)))
        if loaded.size:
            raise MechanismError(f"loaded vertices not connected to any member: {loaded[:20].tolist()}", loaded)
    restrained = supports.copy()
    restrained[~used] = True
    return restrained


def _energy_split(sections: dict, k, ul, q_loc, L, P, U, f_eq_loc):
    """Exact energy split (module docstring): ``energy`` (nc,m,3) axial, bending, torsion (J) from the local
    matrices ``k``, local displacements ``ul`` and local uniform loads ``q_loc``; the axial fraction (nc,)
    and 1/2 the external work (nc,) of the nodal loads ``P`` (nc, 6 nv) and the distributed loads."""
    m = L.shape[0]
    E = np.broadcast_to(np.asarray(sections["E"], dtype=np.float64), (m,))
    A = np.asarray(sections["A"], dtype=np.float64)
    Iy = np.asarray(sections["Iy"], dtype=np.float64)
    Iz = np.asarray(sections["Iz"], dtype=np.float64)
    e_ax = 0.5 * k[:, 0, 0] * (ul[..., 6] - ul[..., 0]) ** 2 + q_loc[..., 0] ** 2 * L**3 / (24 * E * A)
    e_to = 0.5 * k[:, 3, 3] * (ul[..., 9] - ul[..., 3]) ** 2
    e_all = 0.5 * np.einsum("cei,eij,cej->ce", ul, k, ul)
    with np.errstate(divide="ignore", invalid="ignore"):  # members without bending stiffness carry no q here
        e_bq = L**5 / (1440 * E) * (np.where(Iz > 0, q_loc[..., 1] ** 2 / np.where(Iz > 0, Iz, 1.0), 0.0)
                                    + np.where(Iy > 0, q_loc[..., 2] ** 2 / np.where(Iy > 0, Iy, 1.0), 0.0))
    e_be = e_all - 0.5 * k[:, 0, 0] * (ul[..., 6] - ul[..., 0]) ** 2 - e_to + e_bq
    energy = np.stack([e_ax, e_be, e_to], axis=-1)
    tot = energy.sum(axis=(1, 2))
    frac = np.where(tot > 0, energy[..., 0].sum(axis=1) / np.where(tot > 0, tot, 1.0), np.nan)
    # 1/2 external work: nodal loads, consistent loads, and the local part of the distributed loads
    work = 0.5 * np.einsum("cd,cd->c", P, U) + 0.5 * np.einsum("cei,cei->c", f_eq_loc, ul) \
        + (q_loc[..., 0] ** 2 * L**3 / (24 * E * A)).sum(axis=1) + e_bq.sum(axis=1)
    return energy, frac, work


# ------------------------------------------------------------------------------------------------
# structure-level helpers (used by FEMCheck and by MemberSizing's iterative mode)
# ------------------------------------------------------------------------------------------------
def vertex_area_loads(V, face_vertices, face_offsets, area_load) -> np.ndarray:
    """Vertical nodal forces (nv,) N of a uniform area load (N/m^2, acting downwards for positive values)
    on the faces: each face's area x load is shared equally by its vertices. Returns the -z force per
    vertex (negative for a downward load)."""
    fv = np.asarray(face_vertices, dtype=np.int64)
    fo = np.asarray(face_offsets, dtype=np.int64)
    a = face_areas(V, fv, fo)
    sizes = np.diff(fo)
    per = np.repeat(a / np.maximum(sizes, 1), sizes)
    fz = np.zeros(V.shape[0])
    np.add.at(fz, fv, -area_load * per)
    return fz


def support_dofs(structure: dict, support_condition: str = "pinned") -> np.ndarray:
    """(nv,6) bool restraint mask: ``supported`` vertices pinned (3 translations) or fixed (all 6)."""
    sup = np.asarray(structure["supported"], dtype=bool)
    mask = np.zeros((sup.shape[0], 6), dtype=bool)
    if support_condition == "pinned":
        mask[sup, :3] = True
    elif support_condition == "fixed":
        mask[sup, :] = True
    else:
        raise ValueError(f"support_condition must be 'pinned' or 'fixed', got {support_condition!r}")
    return mask


def frame_sections(sizing: dict, lengths: np.ndarray) -> dict:
    """Everything the frame analysis and the EC3 check need per member, from a Sizing record: CHS
    properties recomputed from ``outer_diameter``/``wall_thickness``; buckling length, imperfection
    factor, partial factors and C_m from the Sizing's extra fields (defaults: member length, curve a
    (0.21), 1.0, 1.0, 1.0)."""
    m = len(lengths)
    dens = float(sizing.get("density", 7850.0))
    p = chs_properties(np.asarray(sizing["outer_diameter"], dtype=np.float64),
                       np.asarray(sizing["wall_thickness"], dtype=np.float64), dens)
    f_y = float(sizing["f_y"])
    cls = section_class(p["d_over_t"], f_y)
    bl = sizing.get("buckling_length")
    L_cr = (np.asarray(lengths, dtype=np.float64) if bl is None
            else np.broadcast_to(np.asarray(bl, dtype=np.float64), (m,)))
    alpha = np.broadcast_to(np.asarray(sizing.get("imperfection_alpha", 0.21), dtype=np.float64), (m,))
    return {"A": p["A"], "Iy": p["I"], "Iz": p["I"], "J": p["I_t"], "E": float(sizing["E"]), "G": float(sizing["G"]),
            "W": bending_modulus(p["W_pl"], p["W_el"], cls), "i": p["i"], "class": cls, "L_cr": L_cr,
            "alpha": alpha, "mass_per_m": p["mass_per_m"], "f_y": f_y,
            "gamma_m0": float(sizing.get("gamma_m0", 1.0)), "gamma_m1": float(sizing.get("gamma_m1", 1.0)),
            "c_m": float(sizing.get("c_m", 1.0))}


def structure_load_cases(structure: dict, mass_per_m: np.ndarray, load_cases=None,
                         panel_load_source: str = "area_load") -> tuple[list, np.ndarray, np.ndarray]:
    """Nodal loads (nc,nv,6) and member loads (nc,m,3) of the load cases.

    Each load case is a dict (all keys optional): ``name``; ``self_weight`` factor on the member
    self-weight ``mass_per_m g`` (consistent element load, -z; default 1); ``area_load`` factor on the
    panel/area load (default 1); ``extra_area_load_n_per_m2`` a further area load (N/m^2, downwards,
    not factored); ``vertex_load`` factor on the structure's ``vertex_load`` (default 0);
    ``point_loads``: list of ``[vertex, fx, fy, fz]`` (N).

    ``panel_load_source``: ``"area_load"`` (default) recomputes the panel/area load as face area x
    ``structure["area_load_n_per_m2"]``, shared equally by the face's vertices, so that a nominal member
    weight inside ``vertex_load`` is not counted twice (the member weight comes from the chosen sections);
    ``"vertex_load"`` uses ``structure["vertex_load"]`` as the panel/area load instead.
    """
    cases = DEFAULT_LOAD_CASES if not load_cases else load_cases
    V = np.asarray(structure["V"], dtype=np.float64)
    nv = V.shape[0]
    m = len(structure["edges"])
    if panel_load_source == "area_load":
        panel = np.zeros((nv, 3))
        panel[:, 2] = vertex_area_loads(V, structure["face_vertices"], structure["face_offsets"],
                                        float(structure.get("area_load_n_per_m2", 0.0)))
    elif panel_load_source == "vertex_load":
        panel = np.asarray(structure["vertex_load"], dtype=np.float64)
    else:
        raise LoadCaseError(f"panel_load_source must be 'area_load' or 'vertex_load', got {panel_load_source!r}")
    P = np.zeros((len(cases), nv, 6))
    q = np.zeros((len(cases), m, 3))
    names = []
    for c, case in enumerate(cases):
        if not isinstance(case, dict):
            raise LoadCaseError(f"load case {c} must be a dict, got {case!r}")
        unknown = set(case) - {"name", "self_weight", "area_load", "extra_area_load_n_per_m2", "vertex_load",
                               "point_loads"}
        if unknown:
            raise LoadCaseError(f"load case {c}: unknown keys {sorted(unknown)}")
        names.append(str(case.get("name", f"case{c}")))
        P[c, :, :3] += float(case.get("area_load", 1.0)) * panel
        extra = float(case.get("extra_area_load_n_per_m2", 0.0))
        if extra:
            P[c, :, 2] += vertex_area_loads(V, structure["face_vertices"], structure["face_offsets"], extra)
        vl = float(case.get("vertex_load", 0.0))
        if vl:
            P[c, :, :3] += vl * np.asarray(structure["vertex_load"], dtype=np.float64)
        for pl in case.get("point_loads", []) or []:
            P[c, int(pl[0]), :3] += np.asarray(pl[1:4], dtype=np.float64)
        q[c, :, 2] = -float(case.get("self_weight", 1.0)) * np.asarray(mass_per_m, dtype=np.float64) * G_ACC
    return names, P, q


def default_span(V: np.ndarray) -> float:
    """Span used for the displacement limit: the shorter side of the xy bounding box of the vertices (m)."""
    ext = np.ptp(np.asarray(V, dtype=np.float64)[:, :2], axis=0)
    return float(ext.min() if ext.min() > 0 else ext.max())


def frame_check(structure: dict, sizing: dict, *, support_condition: str = "pinned", load_cases=None,
                panel_load_source: str = "area_load", displacement_limit_ratio: float = 300.0,
                span: float | None = None, displacement_limit: float | None = None, solver: str = "auto") -> dict:
    """Analyse the Structure with the Sizing's sections under every load case; EC3 utilization per member.

    Returns the FEMResult fields (``displacement``, ``rotation``, ``end_forces``, ``axial_force``,
    ``axial_energy_fraction`` of load case 0; ``utilization`` and ``max_displacement`` as envelopes over
    the cases; ``displacement_limit``) plus ``case_names``, ``utilization_cases`` (nc,m),
    ``moment_max`` (nc,m), ``axial_force_cases`` (nc,m), ``case_max_displacement``,
    ``case_axial_energy_fraction``, ``member_energy`` (m,3) of case 0, ``reactions`` (nv,6) of case 0,
    ``solve`` (the raw :func:`solve_frame` dict).
    """
    V = np.asarray(structure["V"], dtype=np.float64)
    edges = np.asarray(structure["edges"], dtype=np.int64)
    L = np.linalg.norm(V[edges[:, 1]] - V[edges[:, 0]], axis=1)
    sec = frame_sections(sizing, L)
    names, P, q = structure_load_cases(structure, sec["mass_per_m"], load_cases, panel_load_source)
    res = solve_frame(V, edges, sec, support_dofs(structure, support_condition), P, q, solver=solver)
    util = member_utilization(res["axial_force_end"], res["moment_max"], sec["A"][None], sec["W"][None],
                              sec["i"][None], sec["L_cr"][None], sec["class"][None], E=sec["E"], f_y=sec["f_y"],
                              alpha=sec["alpha"][None], gamma_m0=sec["gamma_m0"], gamma_m1=sec["gamma_m1"],
                              c_m=sec["c_m"])
    disp = np.linalg.norm(res["u"][..., :3], axis=2)                 # (nc,nv)
    case_max = disp.max(axis=1)
    if displacement_limit is None:
        displacement_limit = (default_span(V) if span is None else float(span)) / float(displacement_limit_ratio)
    return {
        "displacement": res["u"][0, :, :3].copy(), "rotation": res["u"][0, :, 3:].copy(),
        "end_forces": res["end_forces"][0].copy(), "axial_force": res["axial_force"][0].copy(),
        "utilization": util.max(axis=0), "axial_energy_fraction": float(res["axial_energy_fraction"][0]),
        "max_displacement": float(case_max.max()), "displacement_limit": float(displacement_limit),
        "case_names": names, "utilization_cases": util, "moment_max": res["moment_max"],
        "axial_force_cases": res["axial_force_end"], "case_max_displacement": case_max.tolist(),
        "case_axial_energy_fraction": [float(x) for x in res["axial_energy_fraction"]],
        "member_energy": res["energy"][0].copy(), "reactions": res["reactions"][0].copy(),
        "member_length": L, "sections": sec, "solve": res,
    }


# ------------------------------------------------------------------------------------------------
# node
# ------------------------------------------------------------------------------------------------
LOAD_CASES_DOC = ("list of load cases, each a dict with optional keys name, self_weight (factor, default 1), "
                  "area_load (factor on the structure's area load, default 1), extra_area_load_n_per_m2 (N/m^2), "
                  "vertex_load (factor on the structure's vertex_load, default 0), "
                  "point_loads ([[vertex, fx, fy, fz], ...] N); "
                  "default: one case 'dead' = self-weight + area load. Case 0 is the 'standard load case' whose "
                  "displacements, forces and energy split are reported.")


#: the design parameters FEMCheck and MemberSizing share (load combinations, stability design): the
#: arguments of :func:`nodegraph.options.option` per field name, declared once for both nodes' options
DESIGN_OPTION_SPECS = {
    "combinations": {"default": None, "type": "json", "unit": "",
                     "doc": "list of load combinations {name, type: 'ULS'|'SLS', factors: {case: factor}}; the basic "
                            "cases are G (member self-weight + panels), Q (variable area load), Q_x_low, Q_x_high, "
                            "Q_y_low, Q_y_high (Q on one half of the plan) and the load_cases; default: EN 1990 6.10 "
                            "gamma_G G + gamma_Q Q on the full plan and on each half, and SLS G + Q"},
    "gamma_g": {"default": 1.35, "min": 0.0, "max": 3.0, "unit": "1",
                "doc": "partial factor of the permanent actions G (EN 1990 Table A1.2(B))"},
    "gamma_q": {"default": 1.5, "min": 0.0, "max": 3.0, "unit": "1",
                "doc": "partial factor of the variable action Q (EN 1990 Table A1.2(B))"},
    "pattern_loads": {"default": True, "doc": "also the variable load on each half of the plan (x and y)"},
    "permanent_area_load_n_per_m2": {"default": None, "min": 0.0, "unit": "N/m^2",
                                     "doc": "permanent part (panels) of the structure's area load; default: the "
                                            "structure's panel_load_n_per_m2 field, else 0 (all variable: safe side)"},
    "stability": {"default": True, "doc": "linear buckling per ULS combination and second-order forces with an "
                                          "equivalent imperfection where alpha_cr < 10 (EN 1993-1-1 5.2, 5.3)"},
    "min_alpha_cr": {"default": 3.0, "min": 1.0, "unit": "1",
                     "doc": "lowest acceptable elastic critical load factor of the ULS combinations"},
    "elements_per_member": {"default": 2, "min": 1, "max": 16, "unit": "1",
                            "doc": "elements per member in the buckling and second-order analyses"},
    "imperfection_ratio": {"default": 300.0, "min": 10.0, "unit": "1",
                           "doc": "amplitude of the equivalent imperfection in the first buckling mode: "
                                  "span / ratio (m), at the mode's peak translation"},
    "imperfection_rule": {"default": "span_ratio", "choices": ("span_ratio", "en1993"), "unit": "",
                          "doc": "'span_ratio': the amplitude span / imperfection_ratio; 'en1993': the unique "
                                 "global and local imperfection of EN 1993-1-1 5.3.2(11) (amplitude from the "
                                 "critical cross-section's slenderness, buckling curve and the mode's curvature "
                                 "there; span / imperfection_ratio where it gives none; not with bracing cables)"},
    "first_order_limit": {"default": 10.0, "min": 1.0, "unit": "1",
                          "doc": "alpha_cr at or above which first-order forces are used (EN 1993-1-1 5.2.1(3))"},
}


def design_option(name: str, doc_prefix: str = ""):
    """The options field of the shared design parameter ``name`` (:data:`DESIGN_OPTION_SPECS`)."""
    spec = dict(DESIGN_OPTION_SPECS[name])
    default = spec.pop("default")
    spec["doc"] = doc_prefix + spec["doc"]
    return option(default, **spec)


def design_kwargs(opts) -> dict:
    """The keyword arguments of :func:`nodes.stability.design_check` (and of :func:`frame_check`: the first
    five) from an options instance with the shared fields (:class:`FEMCheckOptions`, MemberSizingOptions)."""
    return {"support_condition": opts.support_condition, "load_cases": opts.load_cases,
            "panel_load_source": opts.panel_load_source, "displacement_limit_ratio": opts.displacement_limit_ratio,
            "span": opts.span, "combinations": opts.combinations, "gamma_g": opts.gamma_g, "gamma_q": opts.gamma_q,
            "patterns": opts.pattern_loads, "permanent_area_load": opts.permanent_area_load_n_per_m2,
            "n_sub": opts.elements_per_member, "imperfection_ratio": opts.imperfection_ratio,
            "imperfection_rule": opts.imperfection_rule, "first_order_limit": opts.first_order_limit}


FRAME_CHECK_KEYS = ("support_condition", "load_cases", "panel_load_source", "displacement_limit_ratio", "span")


@dataclass(frozen=True)
class FEMCheckOptions:
    """The FEMCheck node's parameters."""

    support_condition: str = option("pinned", choices=("pinned", "fixed"), unit="",
                                    doc="supported vertices: 'pinned' (translations fixed) or 'fixed' (all six DOFs)")
    load_cases: list | None = option(None, type="json", unit="", doc=LOAD_CASES_DOC)
    panel_load_source: str = option("area_load", choices=("area_load", "vertex_load"), unit="",
                                    doc="'area_load': face area x structure.area_load_n_per_m2 (member weight from "
                                        "the sections, no double counting); 'vertex_load': the structure's vertex_load")
    displacement_limit_ratio: float = option(300.0, min=1.0, unit="1",
                                             doc="limit = span / ratio (span: the shorter side of the xy bounding box)")
    span: float | None = option(None, min=0.0, unit="m", doc="span for the displacement limit and the "
                                "imperfection (default: shorter side of the xy bounding box)")
    solver: str = option("auto", choices=("auto", "cholmod", "splu"), unit="",
                         doc="sparse Cholesky (CHOLMOD, scikit-sparse) or SuperLU")
    combinations: list | None = design_option("combinations")
    gamma_g: float = design_option("gamma_g")
    gamma_q: float = design_option("gamma_q")
    pattern_loads: bool = design_option("pattern_loads")
    permanent_area_load_n_per_m2: float | None = design_option("permanent_area_load_n_per_m2")
    stability: bool = design_option("stability")
    min_alpha_cr: float = design_option("min_alpha_cr")
    elements_per_member: int = design_option("elements_per_member")
    imperfection_ratio: float = design_option("imperfection_ratio")
    imperfection_rule: str = design_option("imperfection_rule")
    first_order_limit: float = design_option("first_order_limit")


class FEMCheck(Node):
    type_id = "FEMCheck"
    version = 3
    # inf: a class-4 section; nan: a case without elastic energy
    allow_nonfinite = ("result.utilization", "result.utilization_cases", "result.axial_energy_fraction",
                       "result.case_axial_energy_fraction", "result.utilization_combinations",
                       "result.utilization_first_order",
                       # inf where the second-order analysis found no equilibrium (a failed design, warned)
                       "result.axial_force_governing", "result.combination_max_displacement")
    doc = """Rigid-jointed 3D frame analysis of the structure with the chosen sections (paper section 3.3 step 3
    and section 5: >90% of the elastic energy axial in the basic load case), and its design checks:
    EN 1990 load combinations (ULS 1.35 G + 1.5 Q on the full plan and on each half, SLS G + Q), linear
    buckling per ULS combination, second-order forces with an equivalent imperfection in the first
    buckling mode where alpha_cr < 10 (EN 1993-1-1 5.2, 5.3), EC3 member checks on those forces, the
    SLS displacement limit. Bracing cables given by the Sizing (MemberSizing bracing) are analysed as
    tension-only pretensioned members (slack ones dropped per combination). Displacements, end forces
    and the energy split are those of the standard load case (self-weight + area load, unfactored)."""
    inputs = {"structure": Input("Structure", doc="vertices, members, faces, supports, area load"),
              "sizing": Input("Sizing", doc="sections per member (CHS D, t), steel grade")}
    outputs = {"result": Output("FEMResult", doc="displacements, end forces, utilization, energy split, alpha_cr")}
    options = FEMCheckOptions

    def run(self, ctx, structure, sizing, opts):
        if len(sizing["outer_diameter"]) != len(structure["edges"]):
            raise NodeError(f"sizing has {len(sizing['outer_diameter'])} members, structure {len(structure['edges'])}",
                            input="sizing")
        t0 = time.perf_counter()
        r, d = _fem_analyses(structure, sizing, opts)
        result = _fem_result(r, d)
        metrics = _fem_metrics(structure, sizing, r, d, t0)
        _fem_warnings(ctx, opts, d, metrics, result)
        return {"result": result}, metrics


def _fem_analyses(structure: dict, sizing: dict, opts: FEMCheckOptions) -> tuple[dict, dict]:
    """FEMCheck's two analyses: the standard load case (:func:`frame_check`) and the design checks
    (:func:`nodes.stability.design_check`); analysis errors become NodeErrors naming the input or parameter."""
    from .stability import design_check

    kw = design_kwargs(opts)
    try:
        r = frame_check(structure, sizing, **dict({k: kw[k] for k in FRAME_CHECK_KEYS}, load_cases=None),
                        solver=opts.solver)
        d = design_check(structure, sizing, **kw, stability=opts.stability, solver=opts.solver)
    except MechanismError as e:
        raise NodeError(str(e), input="structure",
                        hint="check the supports (BoundaryInput) or use support_condition='fixed'") from None
    except LoadCaseError as e:
        msg = str(e)
        raise NodeError(msg, param="combinations" if "combination" in msg else "load_cases") from None
    except ValueError as e:
        raise NodeError(str(e), input="structure") from None
    return r, d


def _fem_result(r: dict, d: dict) -> dict:
    """The FEMResult record from the standard load case ``r`` and the design checks ``d``."""
    result = {k: r[k] for k in ("displacement", "rotation", "end_forces", "axial_force", "axial_energy_fraction",
                                "case_names", "utilization_cases", "case_max_displacement",
                                "case_axial_energy_fraction", "member_energy", "reactions")}
    result["moment_max"] = r["moment_max"][0].copy()
    names = d["combination_names"]
    uls = d["uls"]
    result.update({
        "utilization": d["utilization"], "max_displacement": d["max_displacement"],
        "displacement_limit": d["displacement_limit"], "combination_names": list(names),
        "combination_types": list(d["combination_types"]),
        "alpha_cr": [float(a) for a in d["alpha_cr"][uls, 0]],
        "governing_combination": d["governing_combination"].astype(np.int64),
        "axial_force_governing": np.asarray(d["axial_force_governing"], dtype=np.float64),
        "buckling_mode": np.asarray(d["buckling_mode"], dtype=np.float64),
        "buckling_alpha_cr": float(d["buckling_alpha_cr"]),
        "utilization_combinations": d["utilization_combinations"],
        "utilization_first_order": d["utilization_first_order"],
        "combination_max_displacement": d["combination_max_displacement"].tolist(),
        "second_order": d["second_order"].tolist(),
    })
    if d.get("cable_axial_force") is not None:
        result["cable_axial_force"] = d["cable_axial_force"]
        result["cable_active"] = d["cable_active"]
    return result


def _fem_metrics(structure: dict, sizing: dict, r: dict, d: dict, t0: float) -> dict:
    """FEMCheck's metrics (masses, utilization, alpha_cr per combination, energy split, displacements)."""
    s = r["solve"]
    names = d["combination_names"]
    uls = d["uls"]
    e = r["member_energy"].sum(axis=0)
    mass = float(np.sum(r["sections"]["mass_per_m"] * r["member_length"]))
    cable_metrics = {}
    if d.get("cable_axial_force") is not None:
        cable_metrics = {"cable_mass_kg": float(sizing["cable_mass_kg"]), "tube_mass_kg": mass,
                         "cable_max_utilization": float(np.max(d["cable_utilization"])),
                         "cable_slack_fraction": {n: float(1 - a.mean()) for n, a in zip(names, d["cable_active"])}}
        mass += float(sizing["cable_mass_kg"])
    plan = plan_area(structure)
    util_max = float(np.max(d["utilization"]))
    a_min = float(d["buckling_alpha_cr"])
    gov_name = names[int(np.bincount(d["governing_combination"], minlength=len(names)).argmax())]
    per_comb = {n: {"alpha_cr": (float(d["alpha_cr"][c, 0]) if uls[c] else None),
                    "max_utilization": (float(np.max(d["utilization_combinations"][c])) if uls[c] else None),
                    "max_displacement_m": float(d["combination_max_displacement"][c])}
                for c, n in enumerate(names)}
    metrics = {
        "total_mass_kg": mass, "kg_per_m2": mass / plan if plan > 0 else float("nan"),
        "continuous_mass_kg": float(sizing.get("continuous_mass_kg", float("nan"))),
        "max_utilization": util_max,
        "max_utilization_first_order": float(np.max(d["utilization_first_order"])),
        "alpha_cr_min": a_min,
        "alpha_cr_combination": names[d["buckling_combination"]] if d["buckling_combination"] >= 0 else None,
        "governing_combination": gov_name, "combinations": per_comb,
        "sls_ratio": float(d["sls_ratio"]),
        "axial_energy_fraction": r["axial_energy_fraction"],
        "bending_energy_fraction": float(e[1] / e.sum()) if e.sum() > 0 else float("nan"),
        "torsion_energy_fraction": float(e[2] / e.sum()) if e.sum() > 0 else float("nan"),
        "max_displacement_m": d["max_displacement"], "displacement_limit_m": d["displacement_limit"],
        "displacement_ratio": float(d["sls_ratio"]), "imperfection_m": d["imperfection_m"],
        "load_split": d["split_source"], "n_members": len(structure["edges"]), "n_free_dof": s["n_free_dof"],
        "n_dof_stability": d["n_dof"], "solver": s["solver"],
        "buckling_time_s": float(d["time_buckling_s"]), "second_order_time_s": float(d["time_second_order_s"]),
        "solve_time_s": float(time.perf_counter() - t0),
    }
    metrics.update(cable_metrics)
    return metrics


def _fem_warnings(ctx, opts: FEMCheckOptions, d: dict, metrics: dict, result: dict) -> None:
    """FEMCheck's warnings: a failed check (utilization, displacement, alpha_cr, cables) or second-order analysis."""
    names = d["combination_names"]
    util_max, a_min = metrics["max_utilization"], metrics["alpha_cr_min"]
    cable_max = metrics.get("cable_max_utilization")
    if cable_max is not None and not cable_max <= 1.0:
        ctx.warn(f"cable utilization {cable_max:.3g} > 1")
    if opts.stability and not a_min >= opts.min_alpha_cr:
        ctx.warn(f"alpha_cr = {a_min:.3g} < min_alpha_cr = {opts.min_alpha_cr:g} ({metrics['alpha_cr_combination']}): "
                 "the structure is too flexible for a reliable second-order design")
    if not util_max <= 1.0:
        ctx.warn(f"max utilization {util_max:.3g} > 1 ({int(np.sum(d['utilization'] > 1))} members)")
    if not d["sls_ratio"] <= 1.0:
        ctx.warn(f"SLS displacement {d['max_displacement']:.4g} m exceeds the limit {d['displacement_limit']:.4g} m")
    if opts.stability and not np.all(d["second_order_converged"]):
        failed = [n for n, ok in zip(names, d["second_order_converged"]) if not ok]
        if not np.all(np.isfinite(result["axial_force_governing"])):
            # no finite second-order state (alpha_cr <= 1, or K + K_G of the imperfect structure not
            # positive definite): the forces and utilizations of those members are inf, the design fails
            ctx.warn("the second-order analysis with the equivalent imperfection "
                     f"({metrics.get('imperfection_m', float('nan')):.3g} m in the first buckling mode) found "
                     "no equilibrium for: " + ", ".join(failed) + f" (lowest alpha_cr {a_min:.3g}): the "
                     "structure does not carry the design load (utilization inf); stiffen it (MemberSizing "
                     "mode 'iterative'), brace it (bracing='both') or use shorter members")
        else:
            ctx.warn("the second-order analysis did not converge for: " + ", ".join(failed))


def plan_area(structure: dict) -> float:
    """Area of the structure's faces projected on the xy-plane (m^2): the plan area for kg/m^2."""
    V = np.asarray(structure["V"], dtype=np.float64).copy()
    V[:, 2] = 0.0
    return float(face_areas(V, structure["face_vertices"], structure["face_offsets"]).sum())
