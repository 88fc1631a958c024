"""Shell form + stress optimization (paper section 4.1): Jacobians, identities of section 3.1, analytic cases,
and optimized examples checked by the independent weak-form equilibrium of nodes/formstress/check.py."""
import json

import numpy as np
import pytest

from nodegraph.testing import run_node
from nodes.boundary import make_boundary, triangulate_domain
from nodes.formstress.check import lumped_loads, weak_equilibrium
from nodes.formstress.node import FormStressOptimize
from nodes.formstress.shell import (
    NAMES,
    G,
    ShellOptions,
    ShellProblem,
    optimize_shell,
    principal_frames,
)
from nodes.formstress.shell_examples import field_loads
from nodes.solver import check_jacobian

J90 = np.array([[0.0, -1.0], [1.0, 0.0]])


def square(n=300, support="fixed", size=20.0):
    b = make_boundary([[0, 0], [size, 0], [size, size], [0, size]], z=0.0, support=support)
    return b, triangulate_domain(b, target_vertices=n)


def circle(n=300, R=10.0):
    t = np.linspace(0, 2 * np.pi, 32, endpoint=False)
    b = make_boundary(np.c_[R * np.cos(t), R * np.sin(t)].tolist(), z=0.0, support="fixed")
    return b, triangulate_domain(b, target_vertices=n)


def loads_of(field, params):
    return field_loads(field, params)


# ---------------------------------------------------------------- section 3.1 identities
def test_first_form_identities_and_principal_stress():
    rng = np.random.default_rng(3)
    for _ in range(20):
        sx, sy = rng.normal(size=2)
        I = np.array([[1 + sx * sx, sx * sy], [sx * sy, 1 + sy * sy]])
        Dl = np.linalg.det(I)
        assert np.isclose(Dl, 1 + sx * sx + sy * sy)
        assert np.allclose(I @ J90 @ I, Dl * J90)  # I J I = Delta J
        Hp = rng.normal(size=(2, 2))
        Hp = Hp + Hp.T
        S = np.array([[Hp[1, 1], -Hp[0, 1]], [-Hp[0, 1], Hp[0, 0]]])  # S_bar = cofactor of Hess phi
        assert np.allclose(J90.T @ S @ J90, Hp)
        # normal stress on cuts parallel to a: sigma_n = sqrt(Delta) a^T Hphi a / a^T I a (section 3.1);
        # its extrema over all directions are delta * lambda_i, lambda_i eigenvalues of I^-1 Hphi
        th = np.linspace(0, np.pi, 20001)
        A = np.c_[np.cos(th), np.sin(th)]
        # the direct definition: f = S J a / |a|, conormal = Delta^-1/2 J I a / |a|, <u, v> = u^T I v
        na = np.sqrt(np.einsum("ni,ij,nj->n", A, I, A))
        f = (S @ J90 @ A.T).T / na[:, None]
        conormal = (J90 @ I @ A.T).T / (np.sqrt(Dl) * na[:, None])
        sig_n = np.einsum("ni,ij,nj->n", f, I, conormal)
        assert np.allclose(sig_n, np.sqrt(Dl) * np.einsum("ni,ij,nj->n", A, Hp, A) / na ** 2)
        lam = np.sort(np.linalg.eigvals(np.linalg.solve(I, Hp)).real)[::-1]
        assert np.isclose(sig_n.max(), np.sqrt(Dl) * lam[0], rtol=1e-6)
        assert np.isclose(sig_n.min(), np.sqrt(Dl) * lam[1], rtol=1e-6)
        # principal_frames: generalized eigenpairs with unit (Euclidean) eigenvectors, I-orthogonal
        lp, vp = principal_frames(Hp[None], I[None])
        assert np.allclose(lp[0], lam)
        assert np.allclose(Hp @ vp[0], I @ vp[0] * lp[0][None, :])
        assert abs(vp[0][:, 0] @ I @ vp[0][:, 1]) < 1e-10


def test_equilibrium_expansion_and_sign():
    """div(S_bar grad s) = s_xx phi_yy - 2 s_xy phi_xy + s_yy phi_xx (div of a cofactor Hessian vanishes);
    a taut membrane (tension, phi convex) under a downward load sags (s convex): Fbar > 0 downward."""
    rng = np.random.default_rng(0)
    cp, cs = rng.normal(size=10), rng.normal(size=10)

    def cubic(c, x, y):
        return (c[0] * x ** 3 + c[1] * x * x * y + c[2] * x * y * y + c[3] * y ** 3 + c[4] * x * x + c[5] * x * y
                + c[6] * y * y + c[7] * x + c[8] * y + c[9])

    def fd(f, x, y, h=1e-3):  # gradient and Hessian by central differences
        fx = (f(x + h, y) - f(x - h, y)) / (2 * h)
        fy = (f(x, y + h) - f(x, y - h)) / (2 * h)
        fxx = (f(x + h, y) - 2 * f(x, y) + f(x - h, y)) / h ** 2
        fyy = (f(x, y + h) - 2 * f(x, y) + f(x, y - h)) / h ** 2
        fxy = (f(x + h, y + h) - f(x + h, y - h) - f(x - h, y + h) + f(x - h, y - h)) / (4 * h * h)
        return np.array([fx, fy]), np.array([[fxx, fxy], [fxy, fyy]])

    def Sgrad(x, y):
        _, Hp = fd(lambda a, b: cubic(cp, a, b), x, y)
        g, _ = fd(lambda a, b: cubic(cs, a, b), x, y)
        return np.array([[Hp[1, 1], -Hp[0, 1]], [-Hp[0, 1], Hp[0, 0]]]) @ g

    x, y, h = 0.3, -0.2, 1e-3
    div = ((Sgrad(x + h, y) - Sgrad(x - h, y))[0] + (Sgrad(x, y + h) - Sgrad(x, y - h))[1]) / (2 * h)
    _, Hp = fd(lambda a, b: cubic(cp, a, b), x, y)
    _, Hs = fd(lambda a, b: cubic(cs, a, b), x, y)
    expanded = Hs[0, 0] * Hp[1, 1] - 2 * Hs[0, 1] * Hp[0, 1] + Hs[1, 1] * Hp[0, 0]
    assert np.isclose(div, expanded, rtol=1e-4, atol=1e-6)
    # string/membrane: tension T (phi = T r^2/2), sag s = q r^2 / (4T): s_xx phi_yy + s_yy phi_xx = q > 0
    T, q = 3.0, 2.0
    assert np.isclose((q / (2 * T)) * T + (q / (2 * T)) * T, q)


# ---------------------------------------------------------------- Jacobians
@pytest.fixture(scope="module")
def small_problem():
    b = make_boundary([[0, 0], [10, 0], [10, 6], [0, 6]], z=0.0, support=["none", "fixed", "free_z", "fixed"])
    m = triangulate_domain(b, target_vertices=60)
    prob = ShellProblem(m, b, ShellOptions(align_boundary=True, handles=[[5.0, 3.0, 2.0]]))
    var = prob.variables()
    return prob, var


@pytest.mark.parametrize("family", ["C1", "C2", "C4", "C5", "C6", "C7", "C7_boundary", "C8", "fixed_z", "free_edge",
                                    "pin_phi", "handles"])
def test_family_jacobians(small_problem, family):
    prob, var = small_problem
    cons, _ = prob.families()
    c = {c.name: c for c in cons}[family]
    rng = np.random.default_rng(1)
    X = var.x0 + 0.3 * rng.normal(size=var.size)
    assert check_jacobian(c.fn, X) < 1e-6


def test_panel_load_from_density_and_thickness():
    b, m = square(60, size=10.0)
    glass = ShellProblem(m, b, ShellOptions(panel_density_kg_per_m3=2500.0, panel_thickness_m=0.02,
                                            area_load_n_per_m2=0.0))
    assert np.isclose(glass.p_surf_si, 2500.0 * 0.02 * G) and glass.q_plan_si == 0.0
    surf = ShellProblem(m, b, ShellOptions(panel_load_n_per_m2=0.0, area_load_n_per_m2=800.0,
                                           area_load_reference="surface"))
    assert surf.p_surf_si == 800.0 and surf.q_plan_si == 0.0
    with pytest.raises(ValueError):
        ShellProblem(m, b, ShellOptions(panel_density_kg_per_m3=2500.0))


def test_energy_target_irls(small_problem):
    """Target rows: sum (K X)^2 = sum_i w_i sigma_i^2 A with w_i = 1/sqrt(lambda_i^2 + eps) (15), (16);
    at w from the same iterate this equals sum |sigma_i| delta A (eps -> 0), the surface integral (13)."""
    prob, var = small_problem
    X = var.x0.copy()
    K, s = prob.energy_target(X, 0)
    val = np.sum((K @ X - s) ** 2)
    g = {k: prob._get(X, k) for k in NAMES}
    expect = sum(g[f"sigma{i}"] ** 2 / np.sqrt(g[f"lambda{i}"] ** 2 + prob.irls_eps) * prob.A for i in (1, 2)).sum()
    assert np.isclose(val, expect)
    direct = np.sum((np.abs(g["sigma1"]) + np.abs(g["sigma2"])) * g["delta"] * prob.A)
    assert abs(val - direct) < 0.02 * direct


# ---------------------------------------------------------------- analytic cases
def test_paraboloid_known_answer():
    """s = k (x^2 + y^2) under a uniform plan load q, phi = c (x^2 + y^2) with c = q / (8 k) satisfies (10)
    exactly; k < 0 (a dome) gives c < 0: compression in every direction."""
    b, m = circle(400)
    prob = ShellProblem(m, b, ShellOptions(panel_load_n_per_m2=0.0, area_load_n_per_m2=1000.0,
                                           include_member_weight=False, initial_rise_m=0.0))
    x, y = prob.V2.T  # dimensionless, centred
    k = -0.4  # dimensionless curvature: rise 0.1 L over the radius 0.5 L
    c = prob.q_hat / (8 * k)
    s, phi = k * (x * x + y * y), c * (x * x + y * y)
    var = prob.variables(s0=s)
    X = var.x0.copy()
    init = prob.derived(s, phi)
    for name in NAMES:
        X[var[name]] = init[name]
    cons, _ = prob.families()
    for cc in cons:
        if cc.name in ("C1", "C2", "C4", "C5", "C6", "C7", "C8"):
            r = cc.fn(X)[0]
            assert np.sqrt(np.mean(r * r)) < 1e-9, cc.name
    g = {kk: prob._get(X, kk) for kk in NAMES}
    assert np.all(g["sigma1"] < 0) and np.all(g["sigma2"] < 0)
    # sigma_i = delta lambda_i, lambda in {2c, 2c/Delta} (eigenvalues of I^-1 2c Id)
    lam = np.sort(np.c_[2 * c * np.ones_like(x), 2 * c / g["delta"] ** 2], axis=1)[:, ::-1]
    assert np.allclose(np.sort(np.c_[g["lambda1"], g["lambda2"]], axis=1)[:, ::-1], lam)
    # the independent weak-form check agrees
    V = np.c_[m["V"][:, :2], s * prob.L]
    loads = lumped_loads(V, m["F"], plan_load=1000.0)
    chk = weak_equilibrium(V, m["F"], phi * prob.sigma_ref * prob.L ** 2, loads, m["boundary_vertex"], b["polygon"])
    assert chk["max_relative"] < 0.01
    # and detects a wrong potential
    chk2 = weak_equilibrium(V, m["F"], 1.1 * phi * prob.sigma_ref * prob.L ** 2, loads, m["boundary_vertex"],
                            b["polygon"])
    assert chk2["max_relative"] > 0.05


# ---------------------------------------------------------------- optimized examples
def assert_converged(metrics, field, params, boundary, tol=0.01, eq_tol=0.01):
    for name, v in metrics["rms"].items():
        if v is not None:
            assert v < tol, (name, v)
    chk = weak_equilibrium(field["V"], field["F"], field["phi"], loads_of(field, params), field["boundary_vertex"],
                           boundary["polygon"])
    assert chk["max_relative"] < eq_tol, chk
    return chk


def test_circle_supported_all_round_is_compression_only():
    b, m = circle(300)
    params = {"max_iterations": 60}
    field, metrics, hist = optimize_shell(m, b, ShellOptions(**params))
    # 300 vertices: the P1 weak form differs from the fitted derivatives by ~1% of the load (1.2% measured with
    # exact rim heights and s-smoothness 0.01); the 1% criterion is checked at ~1100 vertices (docs/shell.md)
    assert_converged(metrics, field, params, b, eq_tol=0.015)
    scale = np.abs(field["sigma2"]).max()
    assert field["sigma1"].max() < 1e-3 * scale  # compression only (tension positive)
    assert np.isclose(field["member_mass_kg"], 7850 / 235e6 * field["target"])
    assert set(hist) >= {"C1", "C2", "C4", "C5", "C6", "C7", "C8", "fixed_z", "target"}
    # directions are unit 3D tangents: orthogonal to the surface normal (-s_x, -s_y, 1)
    assert np.allclose(np.linalg.norm(field["dir1"], axis=1), 1.0)
    # and orthogonal to each other (C6: a1^T I a2 = 0) where the principal stresses differ by more than 5% of the
    # largest: at a (nearly) isotropic point every direction is principal and C6 does not fix them (the centre
    # of this dome: 0.014 at a vertex with |sigma1 - sigma2| = 0.7% of max |sigma|)
    dot = np.abs(np.sum(field["dir1"] * field["dir2"], 1))
    aniso = np.abs(field["sigma1"] - field["sigma2"]) > 0.05 * np.abs(field["sigma2"]).max()
    assert aniso.mean() > 0.5
    assert dot[aniso].max() < 1e-2 and np.sqrt(np.mean(dot * dot)) < 5e-3


def test_square_alignment():
    b, m = square(600)
    params = {"max_iterations": 60}
    field, metrics, _ = optimize_shell(m, b, ShellOptions(**params))
    # 600 vertices: the P1 weak form and the fitted derivatives differ by ~1% of the load near the boundary
    # (0.5% at 1100 vertices, bench/fig13.py); the 1% criterion is checked on the example graphs
    assert_converged(metrics, field, params, b, eq_tol=0.02)
    assert metrics["alignment_mean_deg"] < 2.0
    assert metrics["alignment_p95_deg"] < 5.0
    fixed = field["vertex_support"] == 2
    # fixed z is held exactly after the soft first phase (docs/shell.md 'Stopping rule and step control')
    assert np.abs(field["V"][fixed, 2]).max() < 1e-9


def test_rectangle_two_free_edges():
    b = make_boundary([[0, 0], [24, 0], [24, 12], [0, 12]], z=0.0, support=["none", "fixed", "none", "fixed"])
    m = triangulate_domain(b, target_vertices=300)
    params = {"max_iterations": 60}
    field, metrics, _ = optimize_shell(m, b, ShellOptions(**params))
    assert_converged(metrics, field, params, b)
    # free edges carry no in-plane traction: Hess(phi) t = 0 there, relative to the stress scale
    free = field["vertex_support"] == 0
    t = np.array([1.0, 0.0])  # both free edges are horizontal
    trac = np.linalg.norm(field["hessian_phi"][free] @ t, axis=1)
    assert trac.max() < 0.05 * np.abs(field["hessian_phi"]).max()


def test_alignment_off_removes_C7_and_handles_pull():
    b, m = square(200, size=16.0)
    f0, m0, h0 = optimize_shell(m, b, ShellOptions(max_iterations=40, align_curvature=False))
    assert m0["rms"]["C7"] is None and "C7" not in h0
    json.dumps(m0, allow_nan=False)  # metrics are strict JSON
    f1, _, _ = optimize_shell(m, b, ShellOptions(max_iterations=40, align_curvature=False,
                                                 handles=[[8.0, 8.0, 4.0]], handle_weight=10.0))
    i = np.argmin(np.linalg.norm(f1["V"][:, :2] - 8.0, axis=1))
    assert abs(f1["V"][i, 2] - 4.0) < abs(f0["V"][i, 2] - 4.0)
    assert abs(f1["V"][i, 2] - 4.0) < 0.2


def test_node_dispatch():
    b, m = square(150, size=12.0)
    out, _ = run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b},
                      params={"mode": "shell", "max_iterations": 30})
    f = out["field"]
    assert f["V"].shape == m["V"].shape and np.all(f["sigma1"] >= f["sigma2"])
