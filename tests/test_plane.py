"""2D FormStressOptimize: sign convention, the Σ|f|ℓ = ∫|σ1|+|σ2| dA (+ boundary members) factor,
guided projection against the convex optimum, Jacobians of the GP families, the node."""
import numpy as np
import pytest
import scipy.sparse as sp

from nodegraph.errors import NodeError
from nodegraph.testing import run_node
from nodes.airy import airy_strip
from nodes.boundary import make_boundary, triangulate_domain
from nodes.formstress.convex import solve_plane_convex
from nodes.formstress.node import FormStressOptimize
from nodes.formstress.plane import (
    LocalQuadratic,
    build_plane_gp,
    build_plane_problem,
    plane_stress_field,
    solve_plane_gp,
)
from nodes.oracle.layout import layout_optimize
from nodes.solver import check_jacobian

TIE = ([[-1, 0], [0, -0.5], [1, 0], [0, 0.5]], [[-1, 0], [0, 0], [1, 0], [0, 0]])


def uniform_tension_case(W=2.0, H=1.0, sigma=1.0, k=6):
    """Rectangle W x H, the sides split into k-1 pieces, lumped loads of a uniform tension sigma (N/m)."""
    ys = np.linspace(0, H, k)
    trib = np.full(k, H / (k - 1))
    trib[[0, -1]] /= 2
    P = [[W, y] for y in ys] + [[0, y] for y in ys[::-1]]
    f = [[sigma * t, 0] for t in trib] + [[-sigma * t, 0] for t in trib[::-1]]
    return P, f


def setup(P, f, h, **kw):
    b = make_boundary(P, forces=f)
    m = triangulate_domain(b, edge_length=h)
    s = airy_strip(b["polygon"], b["forces"])
    return b, m, s, build_plane_problem(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s, **kw)


def test_tie_is_tension_along_its_axis():
    """Two opposite forces pulling apart: the optimum is one bar in tension along the x axis;
    Σ|f|ℓ = |F| d = 2. Inside, near the axis: sigma1 > 0, sigma2 ~ 0, dir1 ~ x."""
    b, m, s, pb = setup(*TIE, 0.08)
    u, info = solve_plane_convex(pb)
    fld = plane_stress_field(m, pb, u)
    V = m["V"]
    near = ~m["boundary_vertex"] & (np.abs(V[:, 1]) < 0.06) & (np.abs(V[:, 0]) < 0.5)
    assert near.sum() > 5
    assert fld["sigma1"][near].mean() > 5 * abs(fld["sigma2"][near]).mean()
    assert fld["sigma1"][near].min() > 0
    assert np.abs(fld["dir1"][near][:, 0]).min() > 0.95
    assert abs(fld["target"] - 2.0) < 0.1 * 2.0
    # Equ. (5): the Hessian is [[s_yy, -s_xy], [-s_xy, s_xx]]: the x-tension shows as phi_yy > 0
    assert fld["hessian_phi"][near][:, 1, 1].mean() > 0


def test_target_equals_truss_volume_measure_uniform_tension():
    """Uniform uniaxial tension sigma in a W x H rectangle: by hand Σ|f|ℓ of the horizontal bars =
    sigma W H = ∫|σ1|+|σ2| dA; no factor 2 (Equ. (6)'s '2 area' counts half the domain per family).
    The convex optimum of the discretization and the layout optimum both match it."""
    W, H, sigma = 2.0, 1.0, 1.0
    P, f = uniform_tension_case(W, H, sigma)
    b, m, s, pb = setup(P, f, 0.1)
    u, info = solve_plane_convex(pb)
    target = info["target"] * pb.Fs * pb.L
    assert abs(target - sigma * W * H) < 0.03 * sigma * W * H
    lay = layout_optimize(np.array(P), np.array(f), 0.25)
    assert abs(lay["volume"] - sigma * W * H) < 1e-6
    # and a uniform field evaluates to exactly sigma W H with this target (phi = sigma y^2 / 2 inside)
    phi = 0.5 * sigma * m["V"][:, 1] ** 2 / (pb.Fs * pb.L)
    a, bb, c = pb.ops["xx"] @ phi, pb.ops["xy"] @ phi, pb.ops["yy"] @ phi
    area_term = pb.area @ np.maximum(np.abs(a + c), np.hypot(a - c, 2 * bb)) * pb.Fs * pb.L
    assert abs(area_term - sigma * W * H) < 1e-9


def test_plane_gp_default_backend_is_banded_and_agrees_with_superlu():
    """The 2D guided projection's default linear solver (banded LAPACK Cholesky in RCM order) gives the
    iterates of an independent factorization (SuperLU) to rounding, round by round."""
    b, m, s, pb = setup(*TIE, 0.08)
    u_b, res_b, info_b = solve_plane_gp(pb, iterations=10)
    u_s, res_s, info_s = solve_plane_gp(pb, iterations=10, backend="splu")
    assert res_b.backend == "banded" and res_s.backend == "splu"
    assert np.abs(u_b - u_s).max() < 1e-8 * np.abs(u_s).max()
    assert np.allclose(info_b["targets"], info_s["targets"], rtol=1e-9)


@pytest.mark.parametrize("formulation", ["nuclear", "eigen"])
def test_gp_vs_convex(formulation):
    b, m, s, pb = setup(*TIE, 0.08)
    _, info = solve_plane_convex(pb)
    u, res, gi = solve_plane_gp(pb, iterations=30, formulation=formulation)
    t_gp = pb.target(u)
    assert t_gp >= info["target"] * (1 - 1e-6)  # the convex optimum is a lower bound
    bound = 1.10 if formulation == "nuclear" else 1.6
    assert t_gp < bound * info["target"]
    assert len(res.history["target"]) == res.iterations + 1
    if formulation == "eigen":
        assert res.rms["C5_det"] < 0.1 and res.rms["C5_trace"] < 0.1  # GP guides: constraints hold approximately


def test_gp_families_jacobians():
    b, m, s, pb = setup(*TIE, 0.15)
    var, cons, ens = build_plane_gp(pb, formulation="eigen")
    X = var.x0 + np.random.default_rng(0).normal(size=var.size) * 0.1
    for c in cons:
        assert check_jacobian(c.fn, X) < 1e-6, c.name


@pytest.mark.parametrize("map_max_nnz", [6_000_000, 0])  # the precomputed linear map / the block products
def test_local_quadratic_assembly_matches_sparse_products(map_max_nnz):
    b, m, s, pb = setup(*TIE, 0.15)
    lq = LocalQuadratic(pb, map_max_nnz=map_max_nnz)
    assert (lq.map is None) == (map_max_nnz == 0)
    n = pb.n
    rng = np.random.default_rng(1)
    R = rng.normal(size=(n, 3, 3))
    Q = R @ R.transpose(0, 2, 1)
    wL = rng.uniform(0.5, 2, size=len(pb.jlen))
    u = rng.normal(size=len(pb.interior))
    ne = lq.assemble(u, lq.coefficients(Q), wL)
    D = [pb.Dxx, pb.Dxy, pb.Dyy]
    h0 = [pb.hxx0, pb.hxy0, pb.hyy0]
    KtK = sum(D[p].T @ sp.diags(Q[:, p, q]) @ D[q] for p in range(3) for q in range(3)) + pb.Jn.T @ sp.diags(wL) @ pb.Jn
    Kts = -sum(D[p].T @ (Q[:, p, q] * h0[q]) for p in range(3) for q in range(3)) - pb.Jn.T @ (wL * pb.jn0)
    assert abs(ne.KtK - KtK).max() < 1e-9 * abs(KtK).max()
    assert np.abs(ne.Kts - Kts).max() < 1e-9 * np.abs(Kts).max()
    h = np.stack(pb.hessian(u), 1)
    j = pb.jumps(u)
    assert np.isclose(ne.sq, np.einsum("ni,nij,nj->", h, Q, h) + wL @ (j * j))


@pytest.mark.parametrize("map_max_nnz", [6_000_000, 0])
def test_local_quadratic_trace_basis_is_tr_HWH(map_max_nnz):
    """The IRLS energy Σ A_v tr(H_v W_v H_v) (Equ. (15)) in the three-coefficient basis equals the general
    assembly of its 3×3 form, and hᵀQh is tr(HWH) computed from the 2×2 matrices."""
    b, m, s, pb = setup(*TIE, 0.15)
    lq = LocalQuadratic(pb, basis="trace", map_max_nnz=map_max_nnz)
    gen = LocalQuadratic(pb)
    rng = np.random.default_rng(2)
    n = pb.n
    w = rng.normal(size=(n, 2, 2))
    W = w @ w.transpose(0, 2, 1)
    C = np.stack([W[:, 0, 0], W[:, 1, 1], W[:, 0, 1]], axis=1)
    QA = np.einsum("nt,tij->nij", C, LocalQuadratic.BASIS_TRACE)
    wL = rng.uniform(0.5, 2, size=len(pb.jlen))
    u = rng.normal(size=len(pb.interior))
    ne, ref = lq.assemble(u, C, wL), gen.assemble(u, gen.coefficients(QA), wL)
    assert abs(ne.KtK - ref.KtK).max() < 1e-12 * abs(ref.KtK).max()
    assert np.abs(ne.Kts - ref.Kts).max() < 1e-12 * np.abs(ref.Kts).max()
    a, bb, c = pb.hessian(u)
    H = np.stack([np.stack([a, bb], -1), np.stack([bb, c], -1)], -2)
    j = pb.jumps(u)
    assert np.isclose(ne.sq, np.einsum("nij,njk,nki->", H, W, H) + wL @ (j * j))


def test_node_plane_mode_and_errors():
    b = make_boundary(*TIE[:1], forces=TIE[1])
    m = triangulate_domain(b, edge_length=0.15)
    s = airy_strip(b["polygon"], b["forces"])
    out, met = run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b, "strip": s},
                        params={"plane_iterations": 5})
    f = out["field"]
    assert met["mode"] == "plane" and f["sigma1"].shape == (len(m["V"]),)
    assert np.all(f["sigma1"] >= f["sigma2"])
    assert len(out["history"]["target_N_m"]) == 6
    with pytest.raises(NodeError) as e:
        run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b}, params={"mode": "plane"})
    assert e.value.input == "strip"


def test_node_p2_discretization():
    """discretization "p2" (solver convex): the node's target is the P2 optimum of nodes/formstress/p2.py;
    the per-vertex Hessian is the area-weighted average of the face Hessians; other solvers are refused."""
    from nodes.formstress.p2 import p2_face_hessian_at_vertices, solve_plane_p2

    b = make_boundary(*TIE[:1], forces=TIE[1])
    m = triangulate_domain(b, edge_length=0.15)
    s = airy_strip(b["polygon"], b["forces"])
    out, met = run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b, "strip": s},
                        params={"discretization": "p2", "solver": "convex"})
    f = out["field"]
    r = solve_plane_p2(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s)
    assert abs(f["target"] - r["target_n_m"]) < 1e-6 * r["target_n_m"]
    assert f["target"] >= 2.0 - 1e-6  # an upper bound of the bar's Σ|f|ℓ = 2
    assert met["discretization"] == "p2" and f["hessian_phi"].shape == (len(m["V"]), 2, 2)
    Hv = p2_face_hessian_at_vertices(m["F"], r["problem"].area, r["hessian"], len(m["V"]))
    assert np.allclose(f["hessian_phi"], Hv, atol=1e-6 * np.abs(Hv).max())
    assert np.all(f["sigma1"] >= f["sigma2"])
    with pytest.raises(NodeError):
        run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b, "strip": s},
                 params={"discretization": "p2", "solver": "guided_projection"})


def test_sharp_spike_corner_is_fitted():
    """A polygon with a 23 deg spike (and a 6 deg nearly straight corner): at 3000 vertices the spike's
    vertex sees its rings only inside a narrow wedge, the cubic fit's normal matrix has a condition number
    between 1e8 and 1e10 ("derivative fit under-determined" before); it is fitted, and the plane problem
    keeps the equilibrium identity of the strip: the target at φ of the strip's interpolation is finite."""
    P = [[9.6457, 1.7364], [3.5163, 0.8219], [0.7429, 3.0173], [-5.1465, 0.3452], [-9.9775, 0.4743],
         [-3.9849, -5.3916], [5.204, -1.0036]]
    f = np.array([[0.0, 0.0], [0.0, 0.0], [-1.0, 0.3], [0.4, -0.8], [0.0, 0.0], [0.2, 1.0], [0.0, 0.0]])
    # self-equilibrated loads at vertices 2, 3, 5 (net force and moment removed)
    Pa = np.asarray(P)
    idx = np.array([2, 3, 5])
    A = np.zeros((3, 6))
    A[0, 0::2] = A[1, 1::2] = 1.0
    r = Pa[idx] - Pa.mean(axis=0)
    A[2, 0::2], A[2, 1::2] = -r[:, 1], r[:, 0]
    x = f[idx].ravel()
    f[idx] = (x - A.T @ np.linalg.solve(A @ A.T, A @ x)).reshape(-1, 2)
    b = make_boundary(P, forces=f.tolist())
    m = triangulate_domain(b, target_vertices=3000)
    s = airy_strip(b["polygon"], b["forces"])
    pb = build_plane_problem(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s)
    assert pb.n == len(m["V"]) and np.isfinite(pb.target(np.zeros(len(pb.interior))))
