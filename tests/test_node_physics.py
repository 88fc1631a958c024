"""Node-level physics tests: every paper node run through its node class (``nodegraph.testing.run_node``),
its output checked against a physical property recomputed here, independently of the node's own code and
metrics (equilibrium of the output, an analytic case, an independent solver or recomputation). Each test
would fail if the node returned a plausible-looking wrong answer (a stub with the right shapes).

The helpers below (finite differences, cut integrals, section properties, the Airy strip of the loads,
mesh topology) are written for these tests from the paper's and EN 1993-1-1's formulas; they share no
code with nodes/.
"""
from __future__ import annotations

import numpy as np
import pytest
from test_fem_structures import funicular_gridshell

from nodegraph.errors import NodeError
from nodegraph.testing import run_node
from nodes.airy import AiryStrip
from nodes.boundary import BoundaryInput
from nodes.fem import FEMCheck
from nodes.formstress.node import FormStressOptimize
from nodes.quad.node import CrossField, QuadExtract
from nodes.sizing import MemberSizing

G_ACC = 9.81           # m/s^2 (the project's gravity)
STEEL_E = 210e9        # Pa, EN 1993-1-1 3.2.6
STEEL_RHO = 7850.0     # kg/m^3, EN 1991-1-1 Table A.4
J90 = np.array([[0.0, -1.0], [1.0, 0.0]])  # counter-clockwise quarter turn

TIE = ([[-1.0, 0.0], [0.0, -0.5], [1.0, 0.0], [0.0, 0.5]], [[-1.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])


# ------------------------------------------------------------------------------------------------ helpers
def tri_areas(V2, F):
    a, b, c = V2[F[:, 0]], V2[F[:, 1]], V2[F[:, 2]]
    return 0.5 * ((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])


def hat_gradients(V2, F):
    """(3, nf, 2): gradient of the barycentric coordinate of each triangle corner (P1 hat functions)."""
    A = tri_areas(V2, F)
    out = []
    for k in range(3):
        p1, p2 = V2[F[:, (k + 1) % 3]], V2[F[:, (k + 2) % 3]]
        e = p2 - p1
        out.append(np.c_[-e[:, 1], e[:, 0]] / (2 * A)[:, None])
    return np.array(out)


def cofactor(H):
    """sigma = [[phi_yy, -phi_xy], [-phi_xy, phi_xx]] (Equ. (5): the stress tensor of the Airy potential)."""
    return np.stack([np.stack([H[:, 1, 1], -H[:, 0, 1]], -1), np.stack([-H[:, 0, 1], H[:, 0, 0]], -1)], -2)


def cut_integrals(V2, F, vals, x0):
    """Integrals along the line x = x0 through the mesh of the piecewise-linear interpolants of the columns of
    ``vals`` (nv, k): (integral of v dy, integral of y v dy) (Simpson per triangle: exact for linear v)."""
    X = V2[:, 0] - x0
    tot = np.zeros(vals.shape[1])
    mom = np.zeros(vals.shape[1])
    for tri in F:
        pts, vv = [], []
        for i, j in ((0, 1), (1, 2), (2, 0)):
            a, b = tri[i], tri[j]
            if (X[a] < 0) != (X[b] < 0):
                t = X[a] / (X[a] - X[b])
                pts.append(V2[a, 1] + t * (V2[b, 1] - V2[a, 1]))
                vv.append(vals[a] + t * (vals[b] - vals[a]))
        if len(pts) == 2:
            (y0, y1), (v0, v1) = pts, vv
            ln = abs(y1 - y0)
            tot += ln * (v0 + v1) / 2
            mom += ln / 6 * (y0 * v0 + 2 * (y0 + y1) * (v0 + v1) / 2 + y1 * v1)
    return tot, mom


def poly_faces(rec):
    """The faces of a PolyMesh / Structure record (flat storage) as a list of vertex index arrays."""
    fv, fo = rec["face_vertices"], rec["face_offsets"]
    return [fv[fo[f]:fo[f + 1]] for f in range(len(fo) - 1)]


def lumped_area_loads(V, faces, q):
    """Vertical nodal loads (nv,3) N of an area load q (N/m^2, downwards) on polygon faces: face area
    |1/2 sum (v_k - c) x (v_k+1 - c)| (c the face centroid) x q, shared equally by the face's vertices."""
    P = np.zeros_like(V)
    for f in faces:
        X = V[f] - V[f].mean(axis=0)
        area = 0.5 * np.linalg.norm(np.cross(X, np.roll(X, -1, axis=0)).sum(axis=0))
        P[f, 2] -= q * area / len(f)
    return P


def strip_potential(P, f):
    """The Airy potential of the loads along the boundary, written out from section 2.3 step 1: on polygon edge
    j the potential is linear with gradient g_j, g_j = g_{j-1} + J f_j (g_0 = 0), continuous at the vertices.
    Returns (g (n,2), value at each polygon vertex (n,))."""
    P = np.asarray(P, float)
    f = np.asarray(f, float)
    n = len(P)
    g = np.zeros((n, 2))
    for j in range(1, n):
        g[j] = g[j - 1] + J90 @ f[j]
    val = np.zeros(n)
    for j in range(1, n):
        val[j] = val[j - 1] + g[j - 1] @ (P[j] - P[j - 1])
    return g, val


def boundary_potential(P, f, X):
    """The strip potential at points X (k,2) on the polygon boundary (each on its nearest edge)."""
    g, val = strip_potential(P, f)
    P = np.asarray(P, float)
    n = len(P)
    out = np.empty(len(X))
    for k, x in enumerate(X):
        d = []
        for j in range(n):
            a, b = P[j], P[(j + 1) % n]
            t = np.clip((x - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
            d.append(np.linalg.norm(a + t * (b - a) - x))
        j = int(np.argmin(d))
        out[k] = val[j] + g[j] @ (x - P[j])
    return out


def remove_affine(V2, u):
    """u minus its least-squares affine part (the Airy potential is defined up to an affine function)."""
    A = np.c_[np.ones(len(V2)), V2]
    return u - A @ np.linalg.lstsq(A, u, rcond=None)[0]


def run_plane(P, f, h, **params):
    o, _ = run_node(BoundaryInput, params={"polygon": P, "forces": f, "edge_length": h})
    s, _ = run_node(AiryStrip, inputs={"boundary": o["boundary"]})
    out, met = run_node(FormStressOptimize, inputs={"mesh": o["mesh"], "boundary": o["boundary"],
                                                    "strip": s["strip"]}, params=params)
    return out["field"], met


# ------------------------------------------------------------------------------ FormStressOptimize, plane
@pytest.fixture(scope="module")
def tie_field():
    return run_plane(*TIE, 0.08)


def test_plane_boundary_values_are_the_airy_potential_of_the_loads(tie_field):
    """The boundary condition of the plane problem: phi on the boundary equals the Airy potential of the
    given loads (up to an affine function), i.e. the boundary tractions are the loads. The potential is
    recomputed here from the forces; the wrong answer 'phi of other loads' (here: forces scaled by 1.5)
    is far off."""
    f, _ = tie_field
    bv = f["boundary_vertex"]
    V2 = f["V"][bv, :2]
    ref = boundary_potential(TIE[0], TIE[1], V2)
    err = remove_affine(V2, f["phi"][bv] - ref)
    scale = np.ptp(ref)
    assert scale > 0.1
    assert np.abs(err).max() < 1e-9 * scale
    wrong = remove_affine(V2, f["phi"][bv] - 1.5 * ref)
    assert np.abs(wrong).max() > 0.1 * scale


def test_plane_tie_stress_transmits_the_load(tie_field):
    """Two opposite unit forces at the tips of a rhombus: across the cut x = 0 the stresses of the output
    (sigma from the output Hessian by Equ. (5)) carry the normal force 1 N, no shear and no moment about the
    axis; the target lies between the Michell bound |F| d = 2 N m and 10 % above it."""
    f, _ = tie_field
    S = cofactor(f["hessian_phi"])
    vals = np.c_[S[:, 0, 0], S[:, 0, 1]]       # sigma_xx, sigma_xy: traction on a cut with normal +x
    (N, Q), (M, _) = cut_integrals(f["V"][:, :2], f["F"], vals, 0.0)
    assert N == pytest.approx(1.0, abs=0.05)
    assert abs(Q) < 0.02 and abs(M) < 0.02
    assert 2.0 * (1 - 1e-6) <= f["target"] <= 2.2


CANTILEVER = ([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]], [[2.0, 0.5], [0.0, -1.0], [0.0, 0.0], [-2.0, 0.5]])


def test_plane_cantilever_shear_and_boundary_values():
    """A 2 m x 1 m cantilever: a unit downward load at the free bottom corner, held by a couple and the
    vertical reaction at the left corners. Shear can only pass through the interior (the boundary members
    along the top and bottom edges are horizontal): across every cut x = 0.5, 1, 1.5 the output stresses
    carry the shear force -1 N within 10 % (the discretization of the fan at the load); phi on the boundary
    is the Airy potential of these loads."""
    f, _ = run_plane(*CANTILEVER, 0.08)
    S = cofactor(f["hessian_phi"])
    for x0 in (0.5, 1.0, 1.5):
        (_, Q), _ = cut_integrals(f["V"][:, :2], f["F"], np.c_[S[:, 0, 0], S[:, 0, 1]], x0)
        assert Q == pytest.approx(-1.0, abs=0.1), x0
    bv = f["boundary_vertex"]
    ref = boundary_potential(*CANTILEVER, f["V"][bv, :2])
    assert np.abs(remove_affine(f["V"][bv, :2], f["phi"][bv] - ref)).max() < 1e-9 * np.ptp(ref)

def test_plane_principal_stresses_and_directions_are_those_of_sigma(tie_field):
    """sigma1 >= sigma2 are the eigenvalues of the stress tensor sigma = cof(Hessian) and dir1, dir2 its unit
    eigenvectors (not those of the Hessian, which are turned by 90 degrees); near the tie's axis the tension
    points along x."""
    f, _ = tie_field
    S = cofactor(f["hessian_phi"])
    ev = np.linalg.eigvalsh(S)
    scale = np.abs(ev).max()
    assert np.allclose(f["sigma1"], ev[:, 1], atol=1e-9 * scale)
    assert np.allclose(f["sigma2"], ev[:, 0], atol=1e-9 * scale)
    d1, d2 = f["dir1"][:, :2], f["dir2"][:, :2]
    big = np.abs(f["sigma1"] - f["sigma2"]) > 1e-3 * scale
    r1 = np.einsum("nij,nj->ni", S, d1) - f["sigma1"][:, None] * d1
    assert np.abs(r1[big]).max() < 1e-6 * scale
    assert np.allclose(np.linalg.norm(d1, axis=1), 1.0) and np.abs(np.sum(d1 * d2, axis=1)).max() < 1e-9
    V = f["V"]
    axis = ~f["boundary_vertex"] & (np.abs(V[:, 1]) < 0.06) & (np.abs(V[:, 0]) < 0.5)
    assert axis.sum() > 5 and np.abs(d1[axis, 0]).min() > 0.95 and f["sigma1"][axis].min() > 0


def test_plane_without_boundary_members_keeps_the_michell_bound():
    """Without boundary members the whole load goes through the interior: the target is >= |F| d = 2 N m and
    the cut x = 0.5 carries the unit force."""
    f, _ = run_plane(*TIE, 0.08, boundary_members=False)
    S = cofactor(f["hessian_phi"])
    (N, _), _ = cut_integrals(f["V"][:, :2], f["F"], np.c_[S[:, 0, 0], S[:, 0, 1]], 0.5)
    assert f["target"] >= 2.0 * (1 - 1e-6)
    assert N == pytest.approx(1.0, abs=0.1)
    with pytest.raises(NodeError, match="guided_projection only"):
        run_plane(*TIE, 0.08, boundary_members=False, solver="convex")


# ------------------------------------------------------------------------------ FormStressOptimize, shell
Q_PLAN = 1000.0   # N/m^2 of plan area
SIDE = 12.0       # m


@pytest.fixture(scope="module", params=[0.0, 500.0], ids=["plan_load", "plan_and_panel_load"])
def shell_field(request):
    """A square shell fixed on its boundary under a plan load Q_PLAN and (second case) a panel load per
    SURFACE area; no member self-weight, so that the load is known here exactly."""
    o, _ = run_node(BoundaryInput, params={"polygon": [[0, 0], [SIDE, 0], [SIDE, SIDE], [0, SIDE]],
                                           "support": "fixed", "target_vertices": 250})
    out, met = run_node(FormStressOptimize, inputs={"mesh": o["mesh"], "boundary": o["boundary"]},
                        params={"mode": "shell", "panel_load_n_per_m2": request.param, "area_load_n_per_m2": Q_PLAN,
                                "include_member_weight": False})
    return out["field"], met, request.param


def shell_flux(f, panel_load):
    """Per triangle: (area, centroid, sigma grad s, downward load per plan area, hat gradients) with sigma =
    cof(output Hessian) averaged over the corners, grad s the exact gradient of the piecewise-linear output
    surface and the load Q_PLAN + panel_load * sqrt(1 + |grad s|^2) (surface load per plan area)."""
    V2, F = f["V"][:, :2], f["F"]
    A = tri_areas(V2, F)
    g = hat_gradients(V2, F)
    z = f["V"][:, 2]
    gs = sum(g[k] * z[F[:, k], None] for k in range(3))
    S = cofactor(f["hessian_phi"])[F].mean(axis=1)
    load = Q_PLAN + panel_load * np.sqrt(1 + np.sum(gs * gs, axis=1))
    return A, V2[F].mean(axis=1), np.einsum("fij,fj->fi", S, gs), load, g


def test_shell_vertical_equilibrium_weak_form(shell_field):
    """Equ. (10), div(sigma grad s) = F (F: downward load per plan area), in weak form with smooth test
    functions w = sin(m pi x / a) sin(n pi y / a) vanishing on the supported boundary:
    -integral grad w . sigma grad s dA = integral F w dA. The symmetric modes match to 3 %, the
    antisymmetric ones (load integral 0) vanish to 1 % of the load; a stub (flat s, or phi of the wrong
    scale or sign) fails."""
    f, met, panel = shell_field
    assert not met.get("warnings")
    A, c, flux, load, _ = shell_flux(f, panel)
    k = np.pi / SIDE
    ref = None
    for m, n in [(1, 1), (1, 3), (3, 1), (3, 3), (1, 2), (2, 1), (2, 2)]:
        w = np.sin(m * k * c[:, 0]) * np.sin(n * k * c[:, 1])
        gw = np.c_[m * k * np.cos(m * k * c[:, 0]) * np.sin(n * k * c[:, 1]),
                   n * k * np.sin(m * k * c[:, 0]) * np.cos(n * k * c[:, 1])]
        lhs = -np.sum(A * np.einsum("ij,ij->i", gw, flux))
        rhs = np.sum(A * load * w)
        ref = rhs if ref is None else ref
        if m % 2 and n % 2:
            assert lhs == pytest.approx(rhs, rel=0.03), (m, n)
        else:
            assert abs(lhs) < 0.01 * ref, (m, n)


def test_shell_interior_vertices_carry_their_load(shell_field):
    """The same weak form with the hat function of each interior vertex: its residual is its share of the
    load (mean within 6 %, RMS spread < 30 % on this coarse mesh), and all of them together carry the
    interior vertices' load to 5 % (what is left goes into the supports)."""
    f, _, panel = shell_field
    A, _, flux, load, g = shell_flux(f, panel)
    F = f["F"]
    n = len(f["V"])
    R = np.zeros(n)
    Wv = np.zeros(n)
    for k in range(3):
        np.add.at(R, F[:, k], -A * np.einsum("ij,ij->i", g[k], flux))
        np.add.at(Wv, F[:, k], A * load / 3)
    inner = ~f["boundary_vertex"]
    ratio = R[inner] / Wv[inner]
    assert np.mean(ratio) == pytest.approx(1.0, abs=0.06)
    assert np.sqrt(np.mean((ratio - 1) ** 2)) < 0.3
    assert R[inner].sum() == pytest.approx(Wv[inner].sum(), rel=0.05)
    # a dome in compression under a downward load
    assert np.all(f["V"][inner, 2] > 0) and np.median(f["sigma2"][inner]) < 0



def test_shell_total_vertical_reaction_is_the_total_load(shell_field):
    """Global vertical equilibrium: the reaction flux through the boundary, the line integral of
    n . sigma grad s over the boundary edges (sigma grad s of the boundary triangles), is the total load
    integral F dA. The flux is taken half a triangle inside the boundary, where the membrane force of the
    dome is smaller: on this coarse mesh it comes out 10-11 % low (first order in the mesh size), so the
    bound is 0.85 ... 1.02; half the stress or a flat surface would fail."""
    f, _, panel = shell_field
    A, _, flux, load, _ = shell_flux(f, panel)
    F, V2 = f["F"], f["V"][:, :2]
    half = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    face = np.tile(np.arange(len(F)), 3)
    keys = set(map(tuple, half.tolist()))
    outer = np.array([(j, i) not in keys for i, j in half.tolist()])
    t = V2[half[outer, 1]] - V2[half[outer, 0]]
    n_len = np.c_[t[:, 1], -t[:, 0]]          # outward normal x edge length (interior on the left)
    reaction = np.sum(n_len * flux[face[outer]])
    assert 0.85 < reaction / np.sum(A * load) < 1.02

# ------------------------------------------------------------------------------------------ MemberSizing
def csv_catalogue():
    """The section table nodes/data/chs.csv read here: (D, t) in m of every listed CHS."""
    from importlib import resources

    text = resources.files("nodes").joinpath("data/chs.csv").read_text()
    rows = [ln.split(",") for ln in text.splitlines() if ln.strip() and ln[0].isdigit()]
    return np.array(rows, dtype=float) * 1e-3


def annulus(D, t):
    """Area (m^2), second moment (m^4) of the idealized annulus (EN 10210-2 formulas without corner radii)."""
    d = D - 2 * t
    return np.pi / 4 * (D**2 - d**2), np.pi / 64 * (D**4 - d**4)


def axial_resistance(N, L_cr, D, t, f_y, alpha):
    """EN 1993-1-1 6.2.3 (tension, N_pl = A f_y) and 6.3.1 (flexural buckling, N_b = chi A f_y;
    lambda_bar = sqrt(A f_y / N_cr), N_cr = pi^2 E I / L_cr^2, Phi = 0.5 [1 + alpha (lambda_bar - 0.2) +
    lambda_bar^2], chi = 1 / (Phi + sqrt(Phi^2 - lambda_bar^2)) <= 1), gamma_M0 = gamma_M1 = 1."""
    A, I = annulus(D, t)
    lam = np.sqrt(A * f_y / (np.pi**2 * STEEL_E * I / L_cr**2))
    ph = 0.5 * (1 + alpha * (lam - 0.2) + lam**2)
    chi = np.minimum(1.0, 1.0 / (ph + np.sqrt(ph**2 - lam**2)))
    return np.where(N >= 0, A * f_y, chi * A * f_y)


@pytest.mark.parametrize("grade,f_y,kind,alpha", [("S355", 355e6, "hot_finished", 0.21),
                                                   ("S235", 235e6, "cold_formed", 0.49)])
def test_member_sizing_node_sections_carry_their_forces_and_are_the_lightest(grade, f_y, kind, alpha):
    """Every member's utilization recomputed from its section (D, t of the output, EN 1993-1-1 6.2 / 6.3.1,
    buckling length = member length) is <= 1 and equals the reported one; the mass is sum rho A L; every
    lighter section of the table that is not class 4 (D/t > 90 * 235 MPa / f_y, Table 5.2) fails for the
    member, so one size smaller does not do."""
    s = funicular_gridshell()
    s = dict(s, axial_force=s["axial_force"] * 8.0)
    s["axial_force"][:6] = np.abs(s["axial_force"][:6])   # some tension members
    out, met = run_node(MemberSizing, inputs={"structure": s}, params={"grade": grade, "section_kind": kind})
    sz = out["sizing"]
    V, E = s["V"], s["edges"]
    L = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    N = s["axial_force"]
    D, t = sz["outer_diameter"], sz["wall_thickness"]
    names = np.array([f"CHS {1e3 * d:g}x{1e3 * w:g}" for d, w in zip(D, t)])
    assert np.array_equal(names, sz["section"])
    tab = csv_catalogue()
    assert all(np.any(np.all(np.isclose(tab, [d, w], rtol=0, atol=1e-9), axis=1)) for d, w in zip(D, t))
    R = axial_resistance(N, L, D, t, f_y, alpha)
    u = np.abs(N) / R
    assert u.max() <= 1.0 + 1e-12 and u.max() > 0.5
    assert np.allclose(sz["utilization"], u, rtol=1e-9, atol=1e-12)
    A, _ = annulus(D, t)
    assert np.allclose(sz["area"], A, rtol=1e-12)
    assert np.allclose(sz["mass"], STEEL_RHO * A * L, rtol=1e-12)
    assert sz["total_mass_kg"] == pytest.approx(np.sum(STEEL_RHO * A * L), rel=1e-12)
    assert met["total_mass_kg"] == pytest.approx(sz["total_mass_kg"], rel=1e-12)
    assert sz["continuous_mass_kg"] == pytest.approx(np.sum(np.abs(N) * L) * STEEL_RHO / f_y, rel=1e-12)
    # one size smaller fails: every lighter admissible section of the table is over-utilized
    tD, tt = tab[:, 0], tab[:, 1]
    tA, _ = annulus(tD, tt)
    admissible = tD / tt <= 90 * 235e6 / f_y
    loaded = np.flatnonzero(np.abs(N) > 0)
    assert len(loaded) > 0.5 * len(N)
    n_checked = 0
    for e in loaded:
        lighter = admissible & (tA < A[e] * (1 - 1e-9))
        if not lighter.any():
            continue
        Rl = axial_resistance(np.full(lighter.sum(), N[e]), L[e], tD[lighter], tt[lighter], f_y, alpha)
        assert np.all(np.abs(N[e]) > Rl), e
        n_checked += 1
    assert n_checked > 0.5 * len(loaded)


# --------------------------------------------------------------------------------------------- FEMCheck
def standard_load_case(s, sz):
    """The FEMCheck standard load case written out: member self-weight rho A g per metre (downwards, on the
    member), face area x area load shared equally by the face's vertices (downwards). Returns nodal loads
    (nv,3) N and the member weights (m,) N acting at the members' midpoints."""
    V, E = s["V"], s["edges"]
    P = lumped_area_loads(V, poly_faces(s), s["area_load_n_per_m2"])
    A, _ = annulus(sz["outer_diameter"], sz["wall_thickness"])
    L = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    return P, STEEL_RHO * A * L * G_ACC


@pytest.fixture(scope="module")
def small_frame():
    from nodes.sizing import size_members

    s = funicular_gridshell(nx=4, ny=4, lx=8.0, ly=8.0, rise=1.5)
    sz = size_members(s)
    out, met = run_node(FEMCheck, inputs={"structure": s, "sizing": sz}, params={"stability": False})
    return s, sz, out["result"], met


def test_femcheck_reactions_balance_the_applied_loads(small_frame):
    """Sum of the support reactions + all applied loads = 0 in force and in moment about the origin (the
    member weights act at the members' midpoints); the reactions sit on the supported vertices only. A
    solution that is not in equilibrium (e.g. u = 0: reactions = minus the loads at the supports) fails."""
    s, sz, r, _ = small_frame
    P, Wm = standard_load_case(s, sz)
    V, E = s["V"], s["edges"]
    R = r["reactions"]
    assert np.all(R[~s["supported"]] == 0)
    mid = 0.5 * (V[E[:, 0]] + V[E[:, 1]])
    Fm = np.zeros((len(E), 3))
    Fm[:, 2] = -Wm
    total = P.sum(axis=0) + Fm.sum(axis=0)
    assert total[2] < 0
    scale = np.abs(total[2])
    assert np.abs(R[:, :3].sum(axis=0) + total).max() < 1e-8 * scale
    moment = (np.cross(V, R[:, :3]).sum(axis=0) + R[:, 3:].sum(axis=0) + np.cross(V, P).sum(axis=0)
              + np.cross(mid, Fm).sum(axis=0))
    assert np.abs(moment).max() < 1e-8 * scale * np.ptp(V[:, 0])
    # the supports do carry load and the load at the supports alone is much less than the total
    assert abs(P[s["supported"], 2].sum()) < 0.7 * scale


def test_femcheck_small_frame_matches_pynite(small_frame):
    """The same frame and load case solved by PyNite (an independent FEM program; sections from the annulus
    formulas, J = 2 I, pinned supports): displacements and reactions agree to 1e-6 relative."""
    pytest.importorskip("Pynite")
    from Pynite import FEModel3D

    s, sz, r, _ = small_frame
    V, E = s["V"], s["edges"]
    P, Wm = standard_load_case(s, sz)
    A, I = annulus(sz["outer_diameter"], sz["wall_thickness"])
    L = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    model = FEModel3D()
    model.add_material("steel", STEEL_E, STEEL_E / 2.6, 0.3, 0.0)
    for i, (x, y, z) in enumerate(V):
        model.add_node(f"N{i}", float(x), float(y), float(z))
    for e, (a, b) in enumerate(E):
        model.add_section(f"X{e}", float(A[e]), float(I[e]), float(I[e]), float(2 * I[e]))
        model.add_member(f"M{e}", f"N{a}", f"N{b}", "steel", f"X{e}")
        w = -float(Wm[e] / L[e])
        model.add_member_dist_load(f"M{e}", "FZ", w, w)
    for i in np.flatnonzero(s["supported"]):
        model.def_support(f"N{i}", True, True, True, False, False, False)
    for i in np.flatnonzero(P[:, 2]):
        model.add_node_load(f"N{i}", "FZ", float(P[i, 2]))
    model.analyze_linear(check_stability=False)
    nodes = [model.nodes[f"N{i}"] for i in range(len(V))]
    u = np.array([[n.DX["Combo 1"], n.DY["Combo 1"], n.DZ["Combo 1"]] for n in nodes])
    R = np.array([[n.RxnFX["Combo 1"], n.RxnFY["Combo 1"], n.RxnFZ["Combo 1"]] for n in nodes])
    assert np.abs(r["displacement"] - u).max() < 1e-6 * np.abs(u).max()
    assert np.abs(r["reactions"][:, :3] - R).max() < 1e-6 * np.abs(R).max()
    assert np.abs(u).max() > 1e-4   # a real deflection (m), not a stub's zeros


# ------------------------------------------------------------------------------------------- QuadExtract
def locate(V2, F, X, k=12):
    """Containing triangle and barycentric coordinates of points X (n,2) in the triangle mesh (V2, F)
    (the best of the k triangles with the nearest centroids; points on the boundary get the nearest)."""
    from scipy.spatial import cKDTree

    c = V2[F].mean(axis=1)
    _, cand = cKDTree(c).query(X, k=k)
    a, b, cc = V2[F[cand, 0]], V2[F[cand, 1]], V2[F[cand, 2]]
    det = (b - a)[..., 0] * (cc - a)[..., 1] - (b - a)[..., 1] * (cc - a)[..., 0]
    d = X[:, None, :] - a
    l1 = (d[..., 0] * (cc - a)[..., 1] - d[..., 1] * (cc - a)[..., 0]) / det
    l2 = ((b - a)[..., 0] * d[..., 1] - (b - a)[..., 1] * d[..., 0]) / det
    lam = np.stack([1 - l1 - l2, l1, l2], -1)
    best = np.argmax(lam.min(axis=-1), axis=1)
    r = np.arange(len(X))
    return cand[r, best], lam[r, best], lam.min(axis=-1)[r, best]


# a square with a straight-angled loaded vertex on its lower edge (polygon vertex 1) and a reflex corner
QUAD_POLYGON = [[-2.0, -2.0], [0.3, -2.0], [2.0, -2.0], [2.0, 0.4], [0.4, 0.4], [0.4, 2.0], [-2.0, 2.0]]


@pytest.fixture(scope="module")
def quad_case():
    from nodes.quad.synthetic import make_case

    rec, b, _ = make_case("lemon", "dome", polygon=QUAD_POLYGON, target_vertices=700)
    cf, _ = run_node(CrossField, inputs={"field": rec})
    out, met = run_node(QuadExtract, inputs={"cross": cf["cross"], "boundary": b}, params={"edge_length": 0.3})
    return rec, b, cf["cross"], out["mesh"], met


def check_manifold_disk(mesh, polygon):
    """Every edge lies in one or two faces, interior edges are used once in each direction (consistent
    orientation), the boundary edges form one closed loop, Euler characteristic V - E + F = 1 (a disk), no
    vertex repeated in a face, every vertex used, every face counter-clockwise in xy (shoelace here), the
    faces tile the polygon (areas add up to its area). Returns the faces and the boundary loop."""
    faces = poly_faces(mesh)
    V = mesh["V"]
    half = {}
    for f in faces:
        assert len(set(f.tolist())) == len(f) >= 3
        for i, j in zip(f, np.roll(f, -1)):
            assert (int(i), int(j)) not in half
            half[(int(i), int(j))] = True
    und = {tuple(sorted(k)) for k in half}
    boundary = [k for k in half if (k[1], k[0]) not in half]
    assert len(V) - len(und) + len(faces) == 1
    nxt = dict(boundary)
    assert len(nxt) == len(boundary)          # one outgoing boundary edge per boundary vertex
    start = boundary[0][0]
    loop, v = [start], nxt[start]
    while v != start:
        loop.append(v)
        v = nxt[v]
        assert len(loop) <= len(boundary)
    assert len(loop) == len(boundary)
    used = np.zeros(len(V), bool)
    used[np.concatenate(faces)] = True
    assert used.all()
    area = np.array([0.5 * np.sum(V[f, 0] * np.roll(V[f, 1], -1) - np.roll(V[f, 0], -1) * V[f, 1]) for f in faces])
    assert area.min() > 0
    P = np.asarray(polygon, float)
    poly_area = 0.5 * np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])
    assert area.sum() == pytest.approx(poly_area, rel=1e-9)
    return faces, loop


def check_polygon_vertices_kept(mesh, polygon):
    """Every polygon vertex is a vertex of the mesh; the mesh's boundary vertices lie on the polygon and
    the others do not."""
    import shapely

    V2 = mesh["V"][:, :2]
    P = np.asarray(polygon, float)
    assert np.linalg.norm(V2[None] - P[:, None], axis=2).min(axis=1).max() < 1e-9
    ring = shapely.LinearRing(P)
    bv = mesh["boundary_vertex"]
    assert shapely.distance(ring, shapely.points(V2[bv])).max() < 1e-9
    assert shapely.distance(ring, shapely.points(V2[~bv])).min() > 1e-6


def test_quad_mesh_is_a_consistently_oriented_manifold_disk(quad_case):
    """The quad mesh of the lemon field over the notched square is a consistently oriented manifold disk
    tiling the polygon (check_manifold_disk); nearly all faces away from the boundary are quads."""
    _, b, _, mesh, _ = quad_case
    faces, loop = check_manifold_disk(mesh, b["polygon"])
    on_bnd = np.zeros(len(mesh["V"]), bool)
    on_bnd[loop] = True
    inner = [f for f in faces if not on_bnd[f].any()]
    assert len(inner) > 40 and np.mean([len(f) == 4 for f in inner]) >= 0.98


def test_quad_mesh_keeps_the_corners_and_loaded_vertices(quad_case):
    """Every polygon vertex (corners, the reflex corner and the straight-angled vertex on the lower edge,
    where a load would act) is a vertex of the quad mesh, and the boundary of the mesh lies on the polygon."""
    _, b, _, mesh, _ = quad_case
    assert mesh["boundary_vertex"].sum() > 20
    check_polygon_vertices_kept(mesh, b["polygon"])


def test_quad_mesh_of_a_2d_truss_keeps_its_loaded_vertices():
    """The 2D truss pipeline (BoundaryInput with forces, AiryStrip, FormStressOptimize plane, CrossField,
    QuadExtract) on a beam loaded at the middle of its lower edge (a straight-angled polygon vertex) and
    held at its lower corners: the loaded vertex and the supports are mesh vertices, and the mesh is a
    manifold disk tiling the polygon."""
    P = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]]
    forces = [[0.0, 0.5], [0.0, -1.0], [0.0, 0.5], [0.0, 0.0], [0.0, 0.0]]
    o, _ = run_node(BoundaryInput, params={"polygon": P, "forces": forces, "edge_length": 0.06})
    s, _ = run_node(AiryStrip, inputs={"boundary": o["boundary"]})
    fs, _ = run_node(FormStressOptimize, inputs={"mesh": o["mesh"], "boundary": o["boundary"], "strip": s["strip"]})
    cf, _ = run_node(CrossField, inputs={"field": fs["field"]})
    q, _ = run_node(QuadExtract, inputs={"cross": cf["cross"], "boundary": o["boundary"]}, params={"edge_length": 0.15})
    mesh = q["mesh"]
    faces, _ = check_manifold_disk(mesh, P)
    check_polygon_vertices_kept(mesh, P)
    assert len(faces) > 40 and np.mean([len(f) == 4 for f in faces]) > 0.6


def test_quad_edges_follow_the_cross_field(quad_case):
    """Each interior edge of the quad mesh, at its midpoint, makes a small angle with the nearest arm of the
    input cross field (d1 or n x d1 of the triangle containing the midpoint; angle in the tangent plane):
    median < 3 deg, 90 % < 8 deg; the quads also sit on the design surface (z = the field's s interpolated
    at x, y, to the triangle mesh's resolution). A field turned by 30 degrees is far off."""
    rec, _, cross, mesh, _ = quad_case
    V = mesh["V"]
    faces = poly_faces(mesh)
    bnd = mesh["boundary_vertex"]
    E = np.array(sorted({tuple(sorted((int(i), int(j)))) for f in faces for i, j in zip(f, np.roll(f, -1))}))
    E = E[~(bnd[E[:, 0]] & bnd[E[:, 1]])]
    mid = 0.5 * (V[E[:, 0]] + V[E[:, 1]])
    tri, lam, _ = locate(cross["V"][:, :2], cross["F"], mid[:, :2])
    CV, CF = cross["V"], cross["F"]
    n = np.cross(CV[CF[tri, 1]] - CV[CF[tri, 0]], CV[CF[tri, 2]] - CV[CF[tri, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d1 = cross["d1"][tri]
    d2 = np.cross(n, d1)
    e = V[E[:, 1]] - V[E[:, 0]]
    e -= np.sum(e * n, axis=1, keepdims=True) * n
    e /= np.linalg.norm(e, axis=1, keepdims=True)

    def angle(d1, d2):
        c = np.maximum(np.abs(np.sum(e * d1, axis=1)), np.abs(np.sum(e * d2, axis=1)))
        return np.degrees(np.arccos(np.clip(c, -1, 1)))

    ang = angle(d1, d2)
    assert len(ang) > 100
    assert np.median(ang) < 3.0 and np.quantile(ang, 0.9) < 8.0
    rot = np.radians(30)
    assert np.median(angle(np.cos(rot) * d1 + np.sin(rot) * d2, -np.sin(rot) * d1 + np.cos(rot) * d2)) > 10
    # lifted onto z = s(x, y)
    t2, l2, _ = locate(rec["V"][:, :2], rec["F"], V[:, :2])
    z = np.sum(l2 * rec["V"][rec["F"][t2], 2], axis=1)
    assert np.ptp(z) > 0.2
    assert np.abs(V[:, 2] - z).max() < 0.01 * np.ptp(z)


# -------------------------------------------------------------------------------------------- CrossField
@pytest.fixture(scope="module")
def cross_case():
    from nodes.quad.synthetic import make_case

    rec, _, _ = make_case("lemon", "flat", target_vertices=600)
    out, met = run_node(CrossField, inputs={"field": rec}, params={"smoothing": 0.05})
    return rec, out["cross"], met


def vertex_indices_flat(V2, F, theta):
    """Index (quarter turns) of a per-face cross field at every interior vertex of a flat mesh: the turning of
    4 theta around the vertex's ring of faces (ordered by angle), each step wrapped to (-pi, pi]."""
    n = len(V2)
    boundary = np.zeros(n, bool)
    E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    u, cnt = np.unique(E, axis=0, return_counts=True)
    boundary[u[cnt == 1].ravel()] = True
    c = V2[F].mean(axis=1)
    idx = np.zeros(n, int)
    for v in np.flatnonzero(~boundary):
        ring = np.flatnonzero((F == v).any(axis=1))
        ring = ring[np.argsort(np.arctan2(c[ring, 1] - V2[v, 1], c[ring, 0] - V2[v, 0]))]
        w = 4 * theta[ring]
        d = np.diff(np.r_[w, w[0]])
        d = np.pi - np.mod(np.pi - d, 2 * np.pi)
        idx[v] = int(np.rint(d.sum() / (2 * np.pi)))
    return idx


def test_crossfield_singularities_and_alignment(cross_case):
    """The singular vertices and their indices are those found here by summing the turning of the cross
    around every interior vertex (Poincare-Hopf on the flat lemon field: two +1/4 singularities), and away
    from them the cross follows the input principal stress directions where the stress is anisotropic;
    the crosses are unit tangent vectors."""
    rec, cross, _ = cross_case
    V2, F = cross["V"][:, :2], cross["F"]
    d1 = cross["d1"]
    assert np.allclose(np.linalg.norm(d1, axis=1), 1.0) and np.abs(d1[:, 2]).max() < 1e-12
    theta = np.arctan2(d1[:, 1], d1[:, 0])
    idx = vertex_indices_flat(V2, F, theta)
    sv = np.flatnonzero(idx)
    order = np.argsort(cross["singular_vertices"])
    assert np.array_equal(sv, cross["singular_vertices"][order])
    assert np.array_equal(idx[sv], cross["singular_index"][order])
    assert idx.sum() == 2 and len(sv) == 2
    # alignment with the input principal directions (vertex directions averaged per face as crosses)
    th_v = np.arctan2(rec["dir1"][:, 1], rec["dir1"][:, 0])
    w_f = np.exp(4j * th_v[F]).mean(axis=1)
    aniso = np.abs(rec["sigma1"] - rec["sigma2"])[F].min(axis=1)
    dist = np.linalg.norm(V2[F].mean(axis=1)[:, None] - V2[sv][None], axis=2).min(axis=1)
    good = (aniso > np.median(aniso)) & (np.abs(w_f) > 0.9) & (dist > 0.5)
    dev = np.degrees(np.abs(np.angle(np.exp(4j * theta[good]) / w_f[good]))) / 4
    assert good.sum() > 100
    assert np.median(dev) < 2.0 and np.quantile(dev, 0.95) < 6.0


# ------------------------------------------------------------------------------- BoundaryInput, AiryStrip
PENTAGON = [[0.0, 0.0], [6.0, -1.0], [8.0, 3.0], [4.0, 6.0], [-1.0, 4.0]]


def balanced_forces(P, seed=2):
    """Random forces at the polygon vertices made self-equilibrated (net force and moment zero) by a least-
    squares correction."""
    rng = np.random.default_rng(seed)
    P = np.asarray(P, float)
    f = rng.standard_normal((len(P), 2)) * 1000.0
    C = np.zeros((3, 2 * len(P)))
    C[0, 0::2] = 1
    C[1, 1::2] = 1
    C[2, 0::2] = -P[:, 1]
    C[2, 1::2] = P[:, 0]
    x = f.ravel()
    x -= C.T @ np.linalg.solve(C @ C.T, C @ x)
    return x.reshape(-1, 2)


def test_airystrip_node_is_the_potential_of_the_loads():
    """AiryStrip on an irregular pentagon with random balanced forces: the edge gradients and vertex values
    are those written out here (g_j = g_{j-1} + J f_j, continuous values); the force at each vertex is the
    quarter-turned jump of the gradient there, and the last edge closes (g_{n-1} + J f_0 = g_0 = 0)."""
    f = balanced_forces(PENTAGON)
    o, _ = run_node(BoundaryInput, params={"polygon": PENTAGON, "forces": f.tolist(), "edge_length": 2.0})
    out, _ = run_node(AiryStrip, inputs={"boundary": o["boundary"]})
    st = out["strip"]
    g, val = strip_potential(PENTAGON, f)
    assert np.allclose(st["grad"], g, atol=1e-9 * np.abs(g).max())
    assert np.allclose(st["phi_vertex"], val, atol=1e-9 * np.abs(val).max())
    jump = np.roll(st["grad"], -1, axis=0) - st["grad"]          # g_{j+1} - g_j = J f_{j+1}, so f = J^T jump
    assert np.allclose(jump @ J90, np.roll(f, -1, axis=0), atol=1e-9 * np.abs(f).max())
    # phi^j(x) = <grad_j, x> + gamma_j reproduces the vertex values at both ends of every edge
    P = np.asarray(PENTAGON)
    lin = np.sum(st["grad"] * P, axis=1) + st["gamma"]
    lin_next = np.sum(st["grad"] * np.roll(P, -1, axis=0), axis=1) + st["gamma"]
    assert np.allclose(lin, val, atol=1e-9 * np.abs(val).max())
    assert np.allclose(lin_next, np.roll(val, -1), atol=1e-9 * np.abs(val).max())


def test_boundary_input_mesh_tiles_the_polygon_with_its_markers():
    """BoundaryInput's triangulation covers the polygon exactly (counter-clockwise triangles whose areas add
    up to the polygon's), every boundary edge of the mesh lies on the polygon, the polygon vertices are mesh
    vertices (vertex_corner), the boundary vertices carry their polygon edge and its support code, the
    boundary heights interpolate z linearly along the edges, the smallest angle meets min_angle_deg and the
    edge lengths are near the target."""
    z = [0.0, 1.0, 2.0, 0.5, 0.0]
    support = ["fixed", "free_z", "none", "fixed", "fixed"]
    o, met = run_node(BoundaryInput, params={"polygon": PENTAGON, "z": z, "support": support, "edge_length": 0.8,
                                             "min_angle_deg": 28.0})
    m = o["mesh"]
    V, F = m["V"], m["F"]
    P = np.asarray(PENTAGON)
    A = tri_areas(V[:, :2], F)
    poly_area = 0.5 * np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])
    assert A.min() > 0 and A.sum() == pytest.approx(poly_area, rel=1e-12)
    # boundary edges of the triangulation (used by one triangle) lie on the polygon edge of their start
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = {tuple(e) for e in E.tolist()}
    bE = np.array([e for e in E.tolist() if (e[1], e[0]) not in key])
    bv = np.zeros(len(V), bool)
    bv[bE.ravel()] = True
    assert np.array_equal(bv, m["boundary_vertex"])
    n = len(P)
    for i in np.flatnonzero(bv):
        j = m["vertex_edge"][i]
        a, b = P[j], P[(j + 1) % n]
        t = (V[i, :2] - a) @ (b - a) / ((b - a) @ (b - a))
        assert -1e-12 <= t <= 1 + 1e-12
        assert np.linalg.norm(a + t * (b - a) - V[i, :2]) < 1e-9
        assert V[i, 2] == pytest.approx(z[j] + t * (z[(j + 1) % n] - z[j]), abs=1e-9)
    corners = m["vertex_corner"]
    assert np.allclose(V[corners >= 0, :2][np.argsort(corners[corners >= 0])], P, atol=1e-12)
    code = {"none": 0, "free_z": 1, "fixed": 2}
    edge_code = np.array([code[s] for s in support])
    side = bv & (corners < 0)
    assert np.array_equal(m["vertex_support"][side], edge_code[m["vertex_edge"][side]])
    for c in range(n):   # a corner takes the stronger of its two edges
        (i,) = np.flatnonzero(corners == c)
        assert m["vertex_support"][i] == max(edge_code[c], edge_code[c - 1])
    assert np.all(m["vertex_support"][~bv] == -1)
    # quality
    ang = []
    for k in range(3):
        u = V[F[:, (k + 1) % 3], :2] - V[F[:, k], :2]
        w = V[F[:, (k + 2) % 3], :2] - V[F[:, k], :2]
        ang.append(np.degrees(np.arccos(np.sum(u * w, 1) / np.linalg.norm(u, axis=1) / np.linalg.norm(w, axis=1))))
    assert np.min(ang) >= 28.0 - 1e-6
    lengths = np.linalg.norm(V[E[:, 1], :2] - V[E[:, 0], :2], axis=1)
    assert 0.6 < np.median(lengths) / 0.8 < 1.3


# --------------------------------------------------------------------------------------------- Planarize
def plane_deviation(V, faces):
    """Per face with >= 4 vertices: largest distance of its vertices from their least-squares plane (m)."""
    out = []
    for f in faces:
        if len(f) < 4:
            continue
        X = V[f] - V[f].mean(axis=0)
        out.append(np.abs(X @ np.linalg.svd(X)[2][2]).max())
    return np.array(out)


def test_planarize_node_panels_planar_and_vertices_in_equilibrium():
    """Planarize on a perturbed barrel vault (fixed on x = 0 and x = a, free edges y = 0 and y = a): every quad
    is planar (vertex distance from its best-fit plane < 1e-4 of the mean edge length, the input was 50x
    further off), and every vertex that is not supported is in equilibrium, sum_j N_ij e_ij + P_i = 0,
    under the loads written out here (panel + area load x face area shared equally by the face's
    vertices, member weight x length half to each end, all downwards); the loads reported are those."""
    from nodes.planarize.node import Planarize
    from nodes.planarize.synthetic import barrel_case, polymesh

    a = 10.0
    V0, fv, fo, bnd, vs, B = barrel_case(nx=6, bump=0.05, a=a)
    out, _ = run_node(Planarize, inputs={"mesh": polymesh(V0, fv, fo, bnd, vs), "boundary": B},
                      params={"panel_load_n_per_m2": 400.0, "area_load_n_per_m2": 100.0})
    S = out["structure"]
    V, E, N = S["V"], S["edges"], S["axial_force"]
    faces = poly_faces(S)
    L = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    h = L.mean()
    dev = plane_deviation(V, faces)
    dev0 = plane_deviation(V0, poly_faces({"face_vertices": fv, "face_offsets": fo}))
    assert len(dev) == len(faces) and dev.max() < 1e-4 * h and dev0.max() > 50 * dev.max()
    # loads
    P = lumped_area_loads(V, faces, 500.0)
    np.subtract.at(P[:, 2], E[:, 0], 165.0 * L / 2)
    np.subtract.at(P[:, 2], E[:, 1], 165.0 * L / 2)
    assert np.allclose(S["vertex_load"], P, rtol=1e-9, atol=1e-9 * np.abs(P).max())
    # equilibrium of the member forces (tension positive) and the loads
    e = (V[E[:, 1]] - V[E[:, 0]]) / L[:, None]
    R = P.copy()
    np.add.at(R, E[:, 0], N[:, None] * e)
    np.subtract.at(R, E[:, 1], N[:, None] * e)
    free = ~S["supported"]
    total = np.abs(P[:, 2]).sum()
    assert free.sum() > 30 and np.abs(R[free]).max() < 1e-6 * total
    assert np.abs(N).max() > 0.05 * total      # the members do carry the load
    # supports: fixed on x = 0, a at z = 0 (the polygon's heights); the free edges glide along y = 0, a
    sup = S["supported"]
    assert np.array_equal(sup, np.isin(vs, (1, 2)))
    assert np.allclose(V[sup, 2], 0.0, atol=1e-9) and np.allclose(np.minimum(V[sup, 0], a - V[sup, 0]), 0, atol=1e-9)
    edge = bnd & ~sup
    assert np.allclose(np.minimum(V[edge, 1], a - V[edge, 1]), 0, atol=1e-9)
    assert np.allclose(S["force_density"] * L, N)


# ------------------------------------------------------------------------------------------------ TrussLP
def truss_residual(V2, E, f, P2):
    """sum_j f_ij e_ij + P_i per vertex (N), tension positive."""
    d = V2[E[:, 1]] - V2[E[:, 0]]
    e = d / np.linalg.norm(d, axis=1, keepdims=True)
    R = np.array(P2, dtype=float)
    np.add.at(R, E[:, 0], f[:, None] * e)
    np.subtract.at(R, E[:, 1], f[:, None] * e)
    return R


def test_trusslp_node_forces_are_the_lp_optimum_solved_here():
    """TrussLP at fixed geometry on a jittered 4 x 4 net in shear with the cells' diagonals offered: its
    forces balance the loads at every vertex (recomputed here) and their sum |f| l is the optimum of the
    same least-volume LP set up here (net members + both diagonals of every cell, scipy linprog with
    f = f+ - f-), which lies above the Michell optimum 2 N m of the square in shear; the volume is
    sum |f| l / sigma."""
    from scipy.optimize import linprog
    from test_truss2d import _square_in_shear_net

    from nodes.truss2d import TrussLP

    s, _, _ = _square_in_shear_net(4)
    out, met = run_node(TrussLP, inputs={"structure": s}, params={"add_cell_diagonals": True,
                                                                 "allowable_stress_pa": 2.0e8})
    S = out["structure"]
    V2, E, f = S["V"][:, :2], S["edges"], S["axial_force"]
    P2 = s["vertex_load"][:, :2]
    assert np.allclose(S["V"][:, :2], s["V"][:, :2])
    R = truss_residual(V2, E, f, P2)
    assert np.abs(R).max() < 1e-9 * np.abs(P2).max()
    L = np.linalg.norm(V2[E[:, 1]] - V2[E[:, 0]], axis=1)
    sum_fl = np.sum(np.abs(f) * L)
    # the LP written out: candidates = net members + cell diagonals
    fv, fo = s["face_vertices"], s["face_offsets"]
    diag = [(fv[fo[k]], fv[fo[k] + 2]) for k in range(len(fo) - 1)] + \
           [(fv[fo[k] + 1], fv[fo[k] + 3]) for k in range(len(fo) - 1)]
    C = np.r_[s["edges"], np.array(diag)]
    d = V2[C[:, 1]] - V2[C[:, 0]]
    Lc = np.linalg.norm(d, axis=1)
    e = d / Lc[:, None]
    n, m = len(V2), len(C)
    B = np.zeros((2 * n, m))
    for k, (i, j) in enumerate(C):
        B[2 * i:2 * i + 2, k] += e[k]
        B[2 * j:2 * j + 2, k] -= e[k]
    res = linprog(np.r_[Lc, Lc], A_eq=np.c_[B, -B], b_eq=-P2.ravel(), bounds=(0, None), method="highs")
    assert res.status == 0
    assert sum_fl == pytest.approx(res.fun, rel=1e-7)
    assert met["sum_abs_f_l_n_m"] == pytest.approx(sum_fl, rel=1e-9)
    assert 2.0 < sum_fl < 2.5
    assert met["volume_m3"] == pytest.approx(sum_fl / 2.0e8, rel=1e-9)
