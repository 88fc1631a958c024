"""Linear buckling and second-order analysis (nodes/stability.py) against closed forms.

* the consistent geometric stiffness equals N int H'^T H' dx of the Hermite shape functions (Gauss
  quadrature, written out here independently);
* Euler columns (pinned-pinned, cantilever, fixed-fixed): alpha_cr within 0.5 % of pi^2 EI/(K L)^2;
* a pinned-base portal frame's sway mode: k h tan(k h) = 6 I_b h / (I_c L_b), P_cr = k^2 E I_c;
* a pinned circular arch under a uniform radial load of fixed direction (derivation in
  :func:`arch_dead_load_factor`);
* second-order forces of a column with a lateral load against the closed-form amplified moment.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from nodes.fem import solve_frame
from nodes.stability import frame_stability, geometric_stiffness_local, second_order, subdivide_frame

E = 210e9
G = E / 2.6


def sections(m, A=2.14e-3, Iy=3.13e-6, Iz=None, J=None):
    Iz = Iy if Iz is None else Iz
    J = Iy + Iz if J is None else J
    return {"A": np.full(m, A), "Iy": np.full(m, Iy), "Iz": np.full(m, Iz), "J": np.full(m, J), "E": E, "G": G}


def hermite_dN(x, L):
    """Derivatives of the cubic Hermite functions on (v_i, theta_i, v_j, theta_j), theta = v'."""
    s = x / L
    return np.array([(-6 * s + 6 * s**2) / L, 1 - 4 * s + 3 * s**2, (6 * s - 6 * s**2) / L, -2 * s + 3 * s**2])


def test_geometric_stiffness_is_hessian_of_second_order_energy():
    L, N, A, Iy, Iz = 2.3, -1.7e4, 2.1e-3, 3.1e-6, 5.2e-6
    xg, wg = np.polynomial.legendre.leggauss(6)
    x = 0.5 * L * (xg + 1)
    w = 0.5 * L * wg
    B = np.array([hermite_dN(xi, L) for xi in x])                  # (6,4)
    kb = N * np.einsum("g,gi,gj->ij", w, B, B)                     # N int H'^T H'
    kg = geometric_stiffness_local(np.array([L]), np.array([N]), np.array([A]), np.array([Iy]), np.array([Iz]))[0]
    # x-y plane: (v, rz) with rz = v'
    assert np.allclose(kg[np.ix_([1, 5, 7, 11], [1, 5, 7, 11])], kb, rtol=1e-12, atol=1e-9 * abs(N))
    # x-z plane: (w, ry) with ry = -w'
    S = np.diag([1.0, -1.0, 1.0, -1.0])
    assert np.allclose(kg[np.ix_([2, 4, 8, 10], [2, 4, 8, 10])], S @ kb @ S, rtol=1e-12, atol=1e-9 * abs(N))
    # torsion: N (Iy + Iz)/A int theta_x'^2 with linear theta_x
    t = N * (Iy + Iz) / (A * L)
    assert np.allclose(kg[np.ix_([3, 9], [3, 9])], [[t, -t], [-t, t]])
    # nothing on the axial DOFs, symmetric
    assert np.all(kg[[0, 6]] == 0) and np.allclose(kg, kg.T)


def column(bc, n_sub, L=5.0, P=1e3):
    V = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, L]])
    e = np.array([[0, 1]])
    sup = np.zeros((2, 6), bool)
    if bc == "pinned":
        sup[0, [0, 1, 2, 5]] = True                # torsion (rz for a vertical member) held at the base
        sup[1, :2] = True
    elif bc == "cantilever":
        sup[0] = True
    else:  # fixed-fixed, top slides vertically
        sup[0] = True
        sup[1, [0, 1, 3, 4, 5]] = True
    F = np.zeros((1, 2, 6))
    F[0, 1, 2] = -P
    r = frame_stability(V, e, sections(1), sup, F, np.zeros((1, 1, 3)), uls=[True], n_sub=n_sub)
    return r["alpha_cr"][0] * P


@pytest.mark.parametrize("bc,K,n_sub", [("pinned", 1.0, 4), ("cantilever", 2.0, 4), ("fixed", 0.5, 8)])
def test_euler_columns(bc, K, n_sub):
    """The fixed-fixed column needs 8 elements (4 give +0.75 %: its mode has two inflection points)."""
    P_cr = np.pi**2 * E * 3.13e-6 / (K * 5.0) ** 2
    a = column(bc, n_sub)
    assert abs(a[0] / P_cr - 1) < 5e-3
    assert abs(a[1] / P_cr - 1) < 5e-3                             # the same mode in the other plane
    # one element per member overestimates the pinned column by 21.6 % (12/pi^2 - 1): the reason for n_sub
    if bc == "pinned":
        assert abs(column(bc, 1)[0] / P_cr - 12 / np.pi**2) < 1e-9
        assert abs(column(bc, 8)[0] / P_cr - 1) < 1e-4


def portal(h=4.0, Lb=6.0, Ic=3.0e-6, Ib=6.0e-6, P=1e4, n_sub=4):
    V = np.array([[0, 0, 0], [0, 0, h], [Lb, 0, h], [Lb, 0, 0.0]])
    e = np.array([[0, 1], [1, 2], [2, 3]])
    # in-plane (x-z) bending uses I_y for both the vertical columns and the horizontal beam (fem.py axes);
    # out-of-plane stiffness 100x so that the sway mode in the plane is the first one
    sec = {"A": np.full(3, 2e-3), "Iy": np.array([Ic, Ib, Ic]), "Iz": np.full(3, 100 * Ib),
           "J": np.full(3, 100 * Ib), "E": E, "G": G}
    sup = np.zeros((4, 6), bool)
    sup[[0, 3]] = [True, True, True, True, False, True]           # pinned bases, rotation about y free
    sup[[1, 2], 1] = True                                         # no out-of-plane sway
    F = np.zeros((1, 4, 6))
    F[0, [1, 2], 2] = -P
    return V, e, sec, sup, F


def test_portal_frame_sway_mode():
    h, Lb, Ic, Ib, P = 4.0, 6.0, 3.0e-6, 6.0e-6, 1e4
    V, e, sec, sup, F = portal(h, Lb, Ic, Ib, P)
    r = frame_stability(V, e, sec, sup, F, np.zeros((1, 3, 3)), uls=[True], n_sub=4)
    rhs = 6 * Ib * h / (Ic * Lb)
    kh = brentq(lambda x: x * np.tan(x) - rhs, 1e-6, np.pi / 2 - 1e-9)
    P_cr = (kh / h) ** 2 * E * Ic
    assert abs(r["alpha_cr"][0, 0] * P / P_cr - 1) < 5e-3
    mode = r["mode"][0]
    # sway: both column tops move the same way along x, vertical motion of the tops small
    assert mode[1, 0] * mode[2, 0] > 0 and abs(mode[1, 2]) < 0.05


def arch_dead_load_factor(alpha):
    """Critical uniform radial load q_cr R^3 / EI of a pinned circular arch (half-angle alpha), load of
    fixed direction (dead load), inextensional axis, antisymmetric or symmetric mode.

    Derivation. Radial w, tangential v (angle theta in [-alpha, alpha], primes d/dtheta); inextensional
    axis v' = -w; rotation beta = -(v'' + v)/R; curvature change kappa = -(v''' + v')/R^2; pre-buckling
    state pure compression N = -q R. The second variation of the potential energy for a load that keeps
    its direction (no load-stiffness term) is EI int kappa^2 ds + N int beta^2 ds; with f = v'' + v:
    (EI/R^3) int f'^2 - q int f^2. Pinned ends: v = v' = 0 (i.e. int f sin = int f cos = 0, from
    v = int sin(theta - t) f(t) dt) and zero moment f' = 0. Stationarity: f'' + lam f = a sin + b cos,
    q R^3/EI = lam = k^2. Antisymmetric: f = c sin(k theta) + a' sin(theta), f'(alpha) = 0 and
    int f sin = 0 give k cos(k alpha) I2 - cos(alpha) I1 = 0 with I1 = int sin(k t) sin t,
    I2 = int sin^2 t. Symmetric: f = c cos(k theta) + b' cos(theta): -k sin(k alpha) J2 + sin(alpha) J1 = 0,
    J1 = int cos(k t) cos t, J2 = int cos^2 t. (For comparison, the hydrostatic pressure result of
    Timoshenko & Gere, k alpha = pi, i.e. q R^3/EI = pi^2/alpha^2 - 1, includes the load-stiffness term
    and is lower.)"""
    a = alpha

    def anti(k):
        I1 = np.sin((k - 1) * a) / (k - 1) - np.sin((k + 1) * a) / (k + 1)
        I2 = a - np.sin(2 * a) / 2
        return k * np.cos(k * a) * I2 - np.cos(a) * I1

    def sym(k):
        J1 = np.sin((k - 1) * a) / (k - 1) + np.sin((k + 1) * a) / (k + 1)
        J2 = a + np.sin(2 * a) / 2
        return -k * np.sin(k * a) * J2 + np.sin(a) * J1

    roots = []
    for f in (anti, sym):
        ks = np.linspace(1.0 + 1e-3, 40.0, 40000)
        vals = f(ks)
        j = np.flatnonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))[0]
        roots.append(brentq(f, ks[j], ks[j + 1]))
    return min(roots) ** 2


@pytest.mark.parametrize("alpha_deg", [60.0, 90.0])
def test_pinned_arch_radial_dead_load(alpha_deg):
    R, n, I = 10.0, 64, 3.13e-6
    a = np.radians(alpha_deg)
    th = np.linspace(-a, a, n + 1)
    V = np.c_[R * np.sin(th), np.zeros(n + 1), R * np.cos(th)]
    e = np.c_[np.arange(n), np.arange(1, n + 1)]
    sec = sections(n, A=2e-3, Iy=I, Iz=100 * I, J=200 * I)
    sup = np.zeros((n + 1, 6), bool)
    sup[:, 1] = True                                              # in-plane problem
    sup[[0, -1]] = [True, True, True, True, False, True]          # pins, rotation about y free
    q = 1e3                                                       # N/m radial, inwards
    F = np.zeros((1, n + 1, 6))
    ds = R * (th[1] - th[0])
    F[0, :, 0] = -q * ds * np.sin(th)
    F[0, :, 2] = -q * ds * np.cos(th)
    F[0, [0, -1]] *= 0.5
    r = frame_stability(V, e, sec, sup, F, np.zeros((1, n, 3)), uls=[True], n_sub=2)
    q_cr = arch_dead_load_factor(a) * E * I / R**3
    assert abs(r["alpha_cr"][0, 0] * q / q_cr - 1) < 5e-3
    # the pre-buckling state is (nearly) pure compression N = -q R, as the derivation assumes
    lin = solve_frame(V, e, sec, sup, F)
    assert np.allclose(lin["axial_force"][0, 2:-2], -q * R, rtol=2e-2)


def test_subdivide_frame():
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 2, 0.0]])
    e = np.array([[0, 1], [1, 2]])
    Vs, es, parent = subdivide_frame(V, e, 4)
    assert Vs.shape == (3 + 2 * 3, 3) and es.shape == (8, 2)
    assert np.allclose(Vs[:3], V) and np.array_equal(parent, np.repeat([0, 1], 4))
    L = np.linalg.norm(Vs[es[:, 1]] - Vs[es[:, 0]], axis=1)
    assert np.allclose(L, np.repeat([0.25, 0.5], 4))
    assert es[0, 0] == 0 and es[3, 1] == 1 and es[4, 0] == 1 and es[7, 1] == 2


def test_second_order_amplified_moment():
    """Pinned column, axial P and a lateral point load H at mid-height: the exact second-order midspan
    moment is M = H/(2k) tan(kL/2), k = sqrt(P/EI) (Timoshenko & Gere 1.11)."""
    L, I, P, H, n = 5.0, 3.13e-6, 1.0e5, 1.0e3, 16
    z = np.linspace(0, L, n + 1)
    V = np.c_[np.zeros(n + 1), np.zeros(n + 1), z]
    e = np.c_[np.arange(n), np.arange(1, n + 1)]
    sec = sections(n, Iy=I)
    sup = np.zeros((n + 1, 6), bool)
    sup[:, 1] = True
    sup[0, [0, 2, 3, 5]] = True
    sup[-1, 0] = True
    sup[1:, 3] = True
    sup[1:, 5] = True
    F = np.zeros((n + 1, 6))
    F[-1, 2] = -P
    F[n // 2, 0] = H
    lin = solve_frame(V, e, sec, sup, F)
    so = second_order(V, e, sec, sup, F, np.zeros((n, 3)), lin["axial_force"][0], tol=1e-10)
    k = np.sqrt(P / (E * I))
    M_exact = H / (2 * k) * np.tan(k * L / 2)
    assert so["converged"]
    assert abs(so["moment_max"].max() / M_exact - 1) < 2e-3
    assert so["moment_max"].max() > 1.5 * lin["moment_max"].max()   # the amplification is real here
    assert np.allclose(so["axial_force"], -P, rtol=1e-6)


def small_gridshell(n=3, span=8.0, rise=1.5):
    """A 3 x 3 quad gridshell on a biquadratic cap, pinned on its boundary, CHS 48.3x3.2, 1 kN per free node."""
    from nodes.sections import chs_properties

    x, y = np.meshgrid(np.linspace(0, span, n + 1), np.linspace(0, span, n + 1), indexing="ij")
    z = rise * (1 - ((x - span / 2) / (span / 2)) ** 2) * (1 - ((y - span / 2) / (span / 2)) ** 2)
    idx = np.arange(x.size).reshape(x.shape)
    V = np.c_[x.ravel(), y.ravel(), z.ravel()]
    e = np.r_[np.c_[idx[:-1].ravel(), idx[1:].ravel()], np.c_[idx[:, :-1].ravel(), idx[:, 1:].ravel()]]
    bnd = (x.ravel() == 0) | (x.ravel() == span) | (y.ravel() == 0) | (y.ravel() == span)
    p = chs_properties(0.0483, 0.0032)
    m = len(e)
    sec = {"A": np.full(m, p["A"]), "Iy": np.full(m, p["I"]), "Iz": np.full(m, p["I"]), "J": np.full(m, p["I_t"]),
           "E": E, "G": G}
    sup = np.zeros((len(V), 6), bool)
    sup[bnd, :3] = True
    P = np.zeros((len(V), 6))
    P[~bnd, 2] = -1e3
    return V, e, sec, sup, P


def test_nonlinear_limit_point_matches_alpha_cr():
    """An independent corotational total-energy model (nodes/oracle/corotational.py), Newton load stepping
    along the fundamental path: the tangent stiffness loses positive definiteness within 3 % of the linear
    alpha_cr (4 elements per member); at zero displacement its tangent is the linear stiffness of fem.py,
    and at a small load its solution is the linear one."""
    from nodes.fem import assemble_frame, member_axes
    from nodes.oracle.corotational import CorotationalFrame

    V, e, sec, sup, P = small_gridshell()
    m = len(e)
    st = frame_stability(V, e, sec, sup, P[None], np.zeros((1, m, 3)), uls=[True], n_sub=4)
    alpha = st["alpha_cr"][0, 0]
    Vs, es, par = subdivide_frame(V, e, 2)
    _, R = member_axes(Vs, es)
    secs = {k: (v[par] if np.ndim(v) else v) for k, v in sec.items()}
    fr = CorotationalFrame(Vs, es, secs["A"], secs["Iy"], secs["Iz"], secs["J"], E, G, R)
    K0 = fr.tangent(np.zeros(6 * len(Vs)))
    Kl = assemble_frame(Vs, es, secs)["K"].toarray()
    assert np.abs(K0 - Kl).max() < 1e-8 * np.abs(Kl).max()
    sups = np.zeros((len(Vs), 6), bool)
    sups[:len(V)] = sup
    free = np.flatnonzero(~sups.ravel())
    F = np.zeros(6 * len(Vs))
    F[:6 * len(V)] = P.ravel()
    lin = solve_frame(Vs, es, secs, sups, F.reshape(-1, 6))["u"][0].ravel()
    small = fr.load_stepping(F, free, [1e-3 * alpha])
    assert np.abs(small[0][1] - 1e-3 * alpha * lin).max() < 1e-3 * np.abs(small[0][1]).max()
    path = fr.load_stepping(F, free, np.array([0.9, 0.97, 1.03]) * alpha)
    lam = np.array([p[0] for p in path])
    mineig = np.array([p[2] for p in path])
    assert len(path) == 3 and mineig[0] > 0 and mineig[1] > 0 and mineig[2] < 0
    j = 1
    crit = lam[j] + (lam[j + 1] - lam[j]) * mineig[j] / (mineig[j] - mineig[j + 1])
    assert abs(crit / alpha - 1) < 0.03


def braced_panel(P0_ratio, H):
    """A 3 m x 3 m square frame panel (tiny CHS 21.3x2, fixed at the two bottom nodes) with both diagonal
    cables (spiral strand 6 mm), a horizontal load H at a top node."""
    from nodes.sections import cable_catalogue
    from nodes.sizing import cable_fields

    a = 3.0
    V = np.array([[0, 0, 0], [a, 0, 0], [a, a, 0], [0, a, 0.0]])
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    s = {"V": V, "edges": edges, "face_vertices": np.array([0, 1, 2, 3]), "face_offsets": np.array([0, 4]),
         "supported": np.array([True, True, False, False]), "area_load_n_per_m2": 0.0,
         "axial_force": np.zeros(4), "vertex_load": np.zeros((4, 3))}
    ccat = cable_catalogue()
    cables = np.array([[0, 2], [1, 3]])
    sizing = {"outer_diameter": np.full(4, 0.0213), "wall_thickness": np.full(4, 0.002), "f_y": 355e6,
              "E": 210e9, "G": 80.8e9, **cable_fields(V, cables, np.zeros(2, np.int64), ccat, P0_ratio)}
    kw = {"support_condition": "fixed", "stability": False, "displacement_limit_ratio": 300.0,
          "load_cases": [{"name": "H", "self_weight": 0.0, "area_load": 0.0, "point_loads": [[3, H, 0.0, 0.0]]}],
          "combinations": [{"name": "ULS H", "type": "ULS", "factors": {"H": 1.0}}]}
    return s, sizing, kw, a


def test_tension_only_cables_slack_and_pretension():
    """Without pretension the compressed diagonal goes slack and is dropped; the other one carries the
    shear alone: N = H d / a (the frame's racking stiffness is < 1 % of the cable's). With a pretension
    P0 > H d/(2a) both stay taut and share it: the change of the two forces is +- H d/(2a) (antisymmetric
    part), P0' the pretension left after the frame's shortening is the same in both by symmetry."""
    from nodes.stability import design_check

    H = 2.0e3
    s, sz, kw, a = braced_panel(0.0, H)
    d = np.hypot(a, a)
    r = design_check(s, sz, **kw)
    N = r["cable_axial_force"][0]
    assert not r["cable_active"][0, 1] and r["cable_active"][0, 0]
    assert abs(N[0] / (H * d / a) - 1) < 1e-2 and N[1] == 0.0
    # pretension: both taut
    P0 = float(0.6 * sz["cable_resistance_n"][0])
    s, sz, kw, a = braced_panel(0.6, H)
    assert P0 > H * d / (2 * a)
    r = design_check(s, sz, **kw)
    N = r["cable_axial_force"][0]
    assert r["cable_active"][0].all()
    kw0 = dict(kw, load_cases=[{"name": "H", "self_weight": 0.0, "area_load": 0.0, "point_loads": [[3, 0.0, 0, 0]]}])
    N0 = design_check(s, sz, **kw0)["cable_axial_force"][0]
    assert np.isclose(N0[0], N0[1], rtol=1e-9) and 0.9 * P0 < N0[0] <= P0
    dN = N - N0
    # the shear is shared: the antisymmetric part of the change is H d/(2a); the symmetric part (the top
    # beam's axial shortening under H) is small
    assert abs(0.5 * (dN[0] - dN[1]) / (H * d / (2 * a)) - 1) < 1e-2
    assert abs(0.5 * (dN[0] + dN[1])) < 0.05 * H * d / (2 * a)


def coarse_gridshell():
    """The demo with 4.5 m members (tests/data/coarse_gridshell.json: Planarize's structure, 36 vertices,
    60 members, and MemberSizing's sections, alpha_cr 3.48) as (structure, sizing)."""
    import json
    from pathlib import Path

    d = json.loads((Path(__file__).parent / "data" / "coarse_gridshell.json").read_text())
    s = {k: np.asarray(v) for k, v in d["structure"].items()}
    for k, t in (("edges", np.int64), ("face_vertices", np.int64), ("face_offsets", np.int64),
                 ("supported", bool), ("vertex_support", np.int8)):
        s[k] = s[k].astype(t)
    for k in ("area_load_n_per_m2", "panel_load_n_per_m2"):
        s[k] = float(s[k])
    sz = {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in d["sizing"].items()}
    return s, sz


def imperfect_coarse_frame(c, e0=20.0 / 300.0):
    """The coarse gridshell's combination c, members split in 2, with the imperfection e0 in its first
    mode, built as frame_stability builds it: (frame_stability result, Vi, es, secs, sups, Ps, qs, N0, nv)."""
    from nodes.fem import frame_sections, support_dofs
    from nodes.loads import load_combinations

    s, sz = coarse_gridshell()
    V, ed = s["V"], s["edges"]
    nv, m = len(V), len(ed)
    sec = frame_sections(sz, np.linalg.norm(V[ed[:, 1]] - V[ed[:, 0]], axis=1))
    lc = load_combinations(s, sec["mass_per_m"])
    sup = support_dofs(s)
    st = frame_stability(V, ed, sec, sup, lc["P"][[c]], lc["q"][[c]], uls=[True], n_sub=2, imperfection=e0)
    Vs, es, par = subdivide_frame(V, ed, 2)
    ns = len(Vs)
    secs = {k: (np.asarray(v)[par] if np.ndim(v) == 1 and len(v) == m else v) for k, v in sec.items()
            if k in ("A", "Iy", "Iz", "J", "E", "G")}
    sups = np.zeros((ns, 6), bool)
    sups[:nv] = sup
    Ps = np.zeros((ns, 6))
    Ps[:nv] = lc["P"][c]
    qs = lc["q"][c][par]
    lin = solve_frame(Vs, es, secs, sups, Ps, qs)
    phi = st["modes_full"][0].reshape(ns, 6)[:, :3]
    phi = phi / np.linalg.norm(phi, axis=1).max()
    Vi = Vs + (1.0 if np.sum(phi * lin["u"][0][:, :3]) >= 0 else -1.0) * e0 * phi
    return st, Vi, es, secs, sups, Ps, qs, lin["axial_force"][0], nv


def test_second_order_on_a_coarse_gridshell_against_corotational_oracle():
    """Half-plan ULS combination of the coarse gridshell (alpha_cr 4.5) with the span/300 imperfection:
    the P-Delta model (axial strain linear in the displacements, K_G(N) on top) has a spurious limit
    point below the design load (its Picard iteration fails), while the independent corotational
    total-energy model (nodes/oracle/corotational.py) carries the load with a positive definite tangent;
    the default 'consistent' model (moderate-rotation axial strain, symmetric tangent) converges and
    agrees with the oracle within 1 % (translations) and 2 % (rotations) of the largest value."""
    from nodes.fem import _equivalent_loads_local, _scatter, assemble_frame, member_axes
    from nodes.oracle.corotational import CorotationalFrame

    st, Vi, es, secs, sups, Ps, qs, N0, nv = imperfect_coarse_frame(1)
    assert 3.0 < st["alpha_cr"][0, 0] < 10.0 and st["converged"][0]
    pd = second_order(Vi, es, secs, sups, Ps, qs, N0, model="p_delta")
    assert not pd["converged"]
    so = second_order(Vi, es, secs, sups, Ps, qs, N0, tol=1e-10)
    assert so["converged"]
    assert np.abs(so["u"][:nv] - st["u"][0]).max() < 1e-3 * np.abs(st["u"][0]).max()
    asm = assemble_frame(Vi, es, secs)
    f_eq = _equivalent_loads_local(asm["L"], np.einsum("eab,ceb->cea", asm["R"], qs[None]))
    F = Ps.ravel() + _scatter(asm["dofs"], np.einsum("eji,cej->cei", asm["T"], f_eq), 6 * len(Vi))[0]
    _, R = member_axes(Vi, es)
    fr = CorotationalFrame(Vi, es, secs["A"], secs["Iy"], secs["Iz"], secs["J"], secs["E"], secs["G"], R)
    path = fr.load_stepping(F, np.flatnonzero(~sups.ravel()), [0.5, 1.0])
    assert len(path) == 2 and path[-1][2] > 0
    U = path[-1][1].reshape(-1, 6)
    du = np.abs(so["u"][:, :3] - U[:, :3]).max() / np.abs(U[:, :3]).max()
    dr = np.abs(so["u"][:, 3:] - U[:, 3:]).max() / np.abs(U[:, 3:]).max()
    lin = solve_frame(Vi, es, secs, sups, Ps, qs)["u"][0]
    assert du < 0.01 and dr < 0.02, (du, dr)
    assert np.abs(lin[:, :3] - U[:, :3]).max() / np.abs(U[:, :3]).max() > 0.2     # a large second-order effect


def test_second_order_on_a_coarse_gridshell():
    """A coarse gridshell where the imperfection (span/300 in the first mode) changes the axial forces by
    8 % and flips 24 members' signs: a tangent K + K_G(N_0) kept from the perfect geometry's forces has an
    iteration operator of spectral radius > 1 there (a modified Newton diverges); the P-Delta model's
    Picard iteration converges, its result is in equilibrium ((K + K_G(N(u))) u = F), and one P-Delta
    step (K_G of the first-order forces) agrees with PyNite's analyze_PDelta (its own element, geometric
    stiffness and assembly; PyNite does exactly one such step) within 1 %."""
    from nodes.fem import (
        _equivalent_loads_local,
        _scatter,
        _transform,
        assemble_frame,
        member_axes,
        member_forces,
    )
    from nodes.stability import assemble_geometric

    st, Vi, es, secs, sups, Ps, qs, N0, nv = imperfect_coarse_frame(0)
    ns = len(Vi)
    assert 3.0 < st["alpha_cr"][0, 0] < 10.0 and st["second_order"][0] and st["converged"][0]
    lin_i = solve_frame(Vi, es, secs, sups, Ps, qs)
    so = second_order(Vi, es, secs, sups, Ps, qs, N0, tol=1e-10, max_iter=60, model="p_delta")
    assert so["converged"]
    Ns = so["axial_force"]
    assert np.abs(Ns - N0).max() > 0.05 * np.abs(Ns).max()         # the imperfection moves the forces
    # equilibrium of the converged state with its own axial forces
    asm = assemble_frame(Vi, es, secs)
    A_, I_ = secs["A"], secs["Iy"]
    q_loc = np.einsum("eab,ceb->cea", asm["R"], qs[None])
    f_eq = _equivalent_loads_local(asm["L"], q_loc)
    F = Ps.ravel() + _scatter(asm["dofs"], np.einsum("eji,cej->cei", asm["T"], f_eq), 6 * ns)[0]
    _, Ni, Nj, _, _ = member_forces(asm["k_local"], asm["T"], asm["dofs"], so["u"].reshape(1, -1), f_eq, q_loc,
                                    asm["L"])
    assert np.allclose(0.5 * (Ni[0] + Nj[0]), Ns, rtol=0, atol=1e-6 * np.abs(Ns).max())

    def KT(N):
        return asm["K"] + assemble_geometric(asm["T"], asm["dofs"], geometric_stiffness_local(asm["L"], N, A_, I_, I_),
                                             6 * ns)
    free = np.flatnonzero(~sups.ravel())
    res = (F - KT(Ns) @ so["u"].ravel())[free]
    assert np.abs(res).max() < 1e-6 * np.abs(F).max()
    # a tangent kept from the perfect geometry's forces: I - KT(N0)^-1 KT(N*) has spectral radius > 1
    A0 = KT(N0).toarray()[np.ix_(free, free)]
    As = KT(Ns).toarray()[np.ix_(free, free)]
    rho = np.abs(np.linalg.eigvals(np.eye(len(free)) - np.linalg.solve(A0, As))).max()
    assert rho > 1.0, rho
    # one P-Delta step against PyNite
    Pynite = pytest.importorskip("Pynite")
    one = second_order(Vi, es, secs, sups, Ps, qs, lin_i["axial_force"][0], max_iter=1, model="p_delta")
    model = Pynite.FEModel3D()
    for i, (x, y, z) in enumerate(Vi):
        model.add_node(f"N{i}", float(x), float(y), float(z))
    model.add_material("S", float(secs["E"]), float(secs["G"]), 0.3, 0.0)
    for e, (a, b) in enumerate(es):
        model.add_section(f"X{e}", float(secs["A"][e]), float(secs["Iy"][e]), float(secs["Iz"][e]), float(secs["J"][e]))
        model.add_member(f"M{e}", f"N{a}", f"N{b}", "S", f"X{e}")
    for i in np.flatnonzero(sups.any(axis=1)):
        model.def_support(f"N{i}", *[bool(x) for x in sups[i]])
    names = ("FX", "FY", "FZ", "MX", "MY", "MZ")
    for i, j in zip(*np.nonzero(Ps)):
        model.add_node_load(f"N{i}", names[j], float(Ps[i, j]))
    for e, j in zip(*np.nonzero(qs)):
        model.add_member_dist_load(f"M{e}", names[j], float(qs[e, j]), float(qs[e, j]))
    model.add_load_combo("C", {"Case 1": 1.0})
    model.analyze_PDelta(check_stability=False)
    u_p = np.array([[getattr(model.nodes[f"N{i}"], k)["C"] for k in ("DX", "DY", "DZ", "RX", "RY", "RZ")]
                    for i in range(ns)])
    f_p = np.array([model.members[f"M{e}"].T().T @ np.asarray(model.members[f"M{e}"].f("C")).ravel()
                    for e in range(len(es))])
    _, R = member_axes(Vi, es)
    f_o = np.einsum("eji,ej->ei", _transform(R), one["end_forces"])
    fi, mi = np.r_[0:3, 6:9], np.r_[3:6, 9:12]

    def rel(a, b):
        return float(np.abs(a - b).max() / np.abs(b).max())
    d = {"u": rel(one["u"][:, :3], u_p[:, :3]), "rot": rel(one["u"][:, 3:], u_p[:, 3:]),
         "force": rel(f_o[:, fi], f_p[:, fi]), "moment": rel(f_o[:, mi], f_p[:, mi])}
    assert max(d.values()) < 1e-2, d
    # and the second-order effect is much larger than that agreement
    assert rel(lin_i["u"][0][:, :3], u_p[:, :3]) > 0.05


@pytest.mark.parametrize("rel", [1e-10, 1e-6])
def test_stub_member_is_a_rigid_link(rel):
    """A free joint of the small gridshell doubled into two vertices joined by a stub of ``rel`` x the
    member length (what an unwelded planarization leaves; the new vertex takes the joint's two x-members):
    the linear solution, alpha_cr (members split in 2, the stub one element, no geometric stiffness) and
    the second-order solution (consistent model, perfect geometry) equal those of the intact
    gridshell at its joints (translations 2e-4, rotations 2e-3 of the largest, alpha_cr 1e-3). With the
    stub as a beam element (12 EI/L^3 ~ 1e30 times its neighbours') the subdivided frame was a
    numerical mechanism."""
    from nodes.fem import STUB_REL, assemble_frame

    V, e, sec, sup, P = small_gridshell()
    m, nv = len(e), len(V)
    j = 5                                              # a free interior joint
    L0 = np.linalg.norm(V[e[0, 1]] - V[e[0, 0]])
    V2 = np.vstack([V, V[j] + rel * L0 * np.array([0.6, 0.8, 0.0])])
    e2 = e.copy()
    moved = np.flatnonzero((e[:, 0] == j) | (e[:, 1] == j))[:2]
    e2[moved] = np.where(e2[moved] == j, nv, e2[moved])
    e2 = np.vstack([e2, [j, nv]])
    sec2 = {k: (np.r_[v, v[0]] if np.ndim(v) else v) for k, v in sec.items()}
    sup2 = np.vstack([sup, np.zeros((1, 6), bool)])
    P2 = np.vstack([P, np.zeros((1, 6))])
    assert rel < STUB_REL and assemble_frame(V2, e2, sec2)["stub"].tolist() == [False] * m + [True]

    def close(a, b):
        d = np.abs(a - b)
        return (d[:, :3].max() < 2e-4 * np.abs(b[:, :3]).max()) and (d[:, 3:].max() < 2e-3 * np.abs(b[:, 3:]).max())
    l1, l2 = solve_frame(V, e, sec, sup, P), solve_frame(V2, e2, sec2, sup2, P2)
    assert close(l2["u"][0][:nv], l1["u"][0])
    # second order always, on the perfect geometry (the square grid's first two modes are a degenerate pair:
    # the stub may pick another mode of the pair as the imperfection)
    kw = {"uls": [True], "n_sub": 2, "imperfection": 0.0, "first_order_limit": 1e9}
    s1 = frame_stability(V, e, sec, sup, P[None], np.zeros((1, m, 3)), **kw)
    s2 = frame_stability(V2, e2, sec2, sup2, P2[None], np.zeros((1, m + 1, 3)), **kw)
    assert abs(s2["alpha_cr"][0, 0] / s1["alpha_cr"][0, 0] - 1) < 1e-3
    assert s1["second_order"][0] and s1["converged"][0] and s2["converged"][0]
    assert close(s2["u"][0][:nv], s1["u"][0])


@pytest.mark.parametrize("L", [2.5, 5.0])
def test_en1993_unique_imperfection_reproduces_the_buckling_curve(L):
    """EN 1993-1-1 5.3.2(11) on a pinned CHS column: the unique imperfection's amplitude is e0 =
    alpha (lambda - 0.2) M_Rk/N_Rk (its mode is the half sine, N_cr,m / (E I eta'') = 1 / amplitude), and
    under N = chi N_Rk (curve a, gamma_M1 = 1) the second-order cross-section check N/N_Rk + M/M_Rk on the
    imperfect column is 1: the imperfection reproduces the buckling curve (within 1 %, 16 elements; the
    mode's end moments of the cubic elements carry a discretization error of 1.2 % at 8)."""
    from nodes.sections import buckling_reduction, chs_properties

    p = chs_properties(0.0889, 0.004)
    f_y, a_imp = 355e6, 0.21
    sec = {"A": np.array([p["A"]]), "Iy": np.array([p["I"]]), "Iz": np.array([p["I"]]), "J": np.array([p["I_t"]]),
           "E": E, "G": G, "W": np.array([p["W_pl"] if "W_pl" in p else p["W"]]), "f_y": f_y,
           "alpha": np.array([a_imp]), "gamma_m1": 1.0}
    W = float(sec["W"][0])
    chi, lam = buckling_reduction(L, p["i"], E, f_y, a_imp)
    NRk = p["A"] * f_y
    Ned = float(chi) * NRk
    V = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, L]])
    sup = np.zeros((2, 6), bool)
    sup[0, [0, 1, 2, 5]] = True
    sup[1, :2] = True
    F = np.zeros((1, 2, 6))
    F[0, 1, 2] = -Ned
    r = frame_stability(V, np.array([[0, 1]]), sec, sup, F, np.zeros((1, 1, 3)), uls=[True], n_sub=16,
                        imperfection=0.0, imperfection_rule="en1993", first_order_limit=1e9)
    alpha_cr = r["alpha_cr"][0, 0]
    assert abs(alpha_cr * Ned / (np.pi**2 * E * p["I"] / L**2) - 1) < 1e-3
    assert abs(np.sqrt(NRk / (alpha_cr * Ned)) / float(lam) - 1) < 1e-3
    e0 = a_imp * (float(lam) - 0.2) * W / p["A"]
    assert abs(r["imperfection_m"][0] / e0 - 1) < 1e-2, (r["imperfection_m"][0], e0)
    assert r["converged"][0]
    util = Ned / NRk + r["moment_max"][0, 0] / (W * f_y)
    assert abs(util - 1) < 1e-2, util
