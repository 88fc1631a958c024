"""The conforming P2 discretization of the 2D target (nodes/formstress/p2.py): exactness of the face
Hessians and of the normal-derivative jumps, the nuclear-norm identity, the sign convention (a virial
identity that involves every term), upper-bound behaviour against known optima."""
import numpy as np
import pytest

from nodes.airy import J, airy_strip
from nodes.boundary import make_boundary, triangulate_domain
from nodes.formstress.p2 import (
    build_p2_problem,
    p2_face_hessian_at_vertices,
    p2_gradient_coeffs,
    solve_p2_convex,
    solve_plane_p2,
)

SQUARE_SHEAR = ([[0, 0], [1, 0], [1, 1], [0, 1]], [[-0.5, -0.5], [-0.5, 0.5], [0.5, 0.5], [0.5, -0.5]])
TIE = ([[-1, 0], [0, -0.5], [1, 0], [0, 0.5]], [[-1, 0], [0, 0], [1, 0], [0, 0]])


def rect_mesh(W, H, nx, ny):
    """Structured W x H rectangle: nx x ny cells, each split into 4 triangles at its centre (so that both
    diagonals of a square domain are mesh lines). Returns the TriMesh-like dict and the polygon."""
    xs, ys = np.linspace(0, W, nx + 1), np.linspace(0, H, ny + 1)
    G = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    C = np.stack(np.meshgrid(0.5 * (xs[1:] + xs[:-1]), 0.5 * (ys[1:] + ys[:-1]), indexing="ij"), -1).reshape(-1, 2)
    V = np.vstack([G, C])
    gid = np.arange((nx + 1) * (ny + 1)).reshape(nx + 1, ny + 1)
    cid = len(G) + np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = gid[:-1, :-1], gid[1:, :-1], gid[1:, 1:], gid[:-1, 1:]  # ccw corners of each cell
    F = np.concatenate([np.stack([p, q, cid], -1).reshape(-1, 3) for p, q in ((a, b), (b, c), (c, d), (d, a))])
    x, y = V[:, 0], V[:, 1]
    tol = 1e-12
    bv = (x < tol) | (x > W - tol) | (y < tol) | (y > H - tol)
    ve = np.full(len(V), -1)
    ve[(y < tol) & (x < W - tol)] = 0
    ve[(x > W - tol) & (y < H - tol)] = 1
    ve[(y > H - tol) & (x > tol)] = 2
    ve[(x < tol) & (y > tol)] = 3
    return {"V": V, "F": F, "boundary_vertex": bv, "vertex_edge": ve}, np.array([[0, 0], [W, 0], [W, H], [0, H]], float)


def red_refine(m, pb):
    """Split every triangle into 4 at its edge midpoints (nested refinement); the midpoints of boundary
    edges get the polygon edge of the edge's counter-clockwise start vertex."""
    F, FE, E = pb.F, pb.face_edges, pb.edges
    n = len(m["V"])
    V = np.vstack([m["V"][:, :2], 0.5 * (m["V"][E[:, 0], :2] + m["V"][E[:, 1], :2])])
    M = n + FE  # midpoint of local edge i (opposite vertex i)
    F2 = np.vstack([np.c_[F[:, 0], M[:, 2], M[:, 1]], np.c_[M[:, 2], F[:, 1], M[:, 0]],
                    np.c_[M[:, 1], M[:, 0], F[:, 2]], np.c_[M[:, 0], M[:, 1], M[:, 2]]])
    bv = np.r_[m["boundary_vertex"], np.zeros(len(E), bool)]
    ve = np.r_[m["vertex_edge"], np.full(len(E), -1)]
    nface = np.bincount(FE.ravel(), minlength=len(E))
    fb, ib = np.nonzero(nface[FE] == 1)
    start = F[fb, (ib + 1) % 3]  # local edge i runs from vertex i+1 to i+2 counter-clockwise
    bv[n + FE[fb, ib]] = True
    ve[n + FE[fb, ib]] = np.asarray(m["vertex_edge"])[start]
    return {"V": V, "F": F2, "boundary_vertex": bv, "vertex_edge": ve}


def domain(P, f, target_vertices):
    b = make_boundary(P, forces=f)
    m = triangulate_domain(b, target_vertices=target_vertices)
    return m, airy_strip(b["polygon"], b["forces"])


def test_nuclear_norm_identity():
    """|λ1| + |λ2| of [[a, b], [b, c]] = max(|a + c|, ‖(a − c, 2b)‖), the cone used per face."""
    rng = np.random.default_rng(1)
    a, b, c = rng.normal(size=(3, 2000))
    lam = np.linalg.eigvalsh(np.stack([np.stack([a, b], -1), np.stack([b, c], -1)], -2))
    assert np.allclose(np.abs(lam).sum(1), np.maximum(np.abs(a + c), np.hypot(a - c, 2 * b)), rtol=0, atol=1e-12)


def test_hessian_gradient_exact_on_quadratics_and_no_jump():
    """For φ a global quadratic interpolated at the P2 nodes: the face Hessians are its Hessian, the
    gradient at random points of every face is its gradient, every interior jump vanishes and the
    vertex average of the face Hessians is the constant Hessian."""
    m, s = domain(*SQUARE_SHEAR, 300)
    pb = build_p2_problem(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s)
    A, B, C, D, E, G = 0.7, -1.3, 0.4, 0.2, -0.5, 0.1
    x, y = pb.X[:, 0], pb.X[:, 1]
    phi = 0.5 * A * x * x + B * x * y + 0.5 * C * y * y + D * x + E * y + G
    a, b, c = pb.hessian(phi)
    assert np.abs(a - A).max() < 1e-9 and np.abs(b - B).max() < 1e-9 and np.abs(c - C).max() < 1e-9
    from nodes.formstress.p2 import _barycentric_gradients

    g, _ = _barycentric_gradients(pb.X[:pb.n_vertices], pb.F)
    rng = np.random.default_rng(2)
    lam = rng.dirichlet(np.ones(3), size=len(pb.F))
    Cg = p2_gradient_coeffs(g, lam)
    grad = np.einsum("fdk,fk->fd", Cg, phi[pb.dofs])
    pts = np.einsum("fk,fkd->fd", lam, pb.X[pb.F])
    exact = np.c_[A * pts[:, 0] + B * pts[:, 1] + D, B * pts[:, 0] + C * pts[:, 1] + E]
    assert np.abs(grad - exact).max() < 1e-9
    jmp = pb.Jm @ phi
    assert np.abs(jmp[~pb.jboundary]).max() < 1e-9
    Hf = np.stack([np.stack([a, b], -1), np.stack([b, c], -1)], -2)
    Hv = p2_face_hessian_at_vertices(pb.F, pb.area, Hf, pb.n_vertices)
    assert np.allclose(Hv, [[A, B], [B, C]], atol=1e-9)


def test_crease_along_a_mesh_line_is_exact():
    """φ = k·max(0, x − x0) with x = x0 a mesh line: no area term, a crease of jump +k (valley: tension)
    along the line of length H, so the interior jump term is exactly k·H; the sample jumps on the line
    are +k, all others 0."""
    W, H, k, x0 = 2.0, 1.0, 0.8, 1.0
    m, P = rect_mesh(W, H, 8, 4)
    strip = airy_strip(P, np.array([[-1, 0], [1, 0], [1, 0], [-1, 0]]) * 0.5)
    pb = build_p2_problem(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], strip)
    Xa = pb.X * pb.L + pb.origin
    phi = k * np.maximum(0.0, Xa[:, 0] - x0)
    a, b, c = pb.hessian(phi)
    assert np.abs(np.r_[a, b, c]).max() < 1e-9
    j = pb.Jm @ phi  # derivative per scaled length: k * L
    Em = 0.5 * (Xa[pb.edges[:, 0]] + Xa[pb.edges[:, 1]])
    on = (np.abs(Em[:, 0] - x0) < 1e-9) & (np.abs(Xa[pb.edges[:, 0], 0] - Xa[pb.edges[:, 1], 0]) < 1e-9)
    on_q = on[pb.jedge]
    assert np.allclose(j[on_q] / pb.L, k, atol=1e-9)
    assert np.abs(j[~on_q & ~pb.jboundary]).max() < 1e-9
    crease = float(pb.jw[~pb.jboundary] @ np.abs(j[~pb.jboundary]))  # (length / L) * (k L)
    assert abs(crease - k * H) < 1e-9


def test_trapezoid_rule_bounds_the_jump_integral():
    """A linear jump with a sign change: the samples' quadrature is >= the exact ∫|j| ds (and equal
    without a sign change)."""
    for ja, jb in ((1.0, -0.5), (0.3, -2.0), (0.2, 1.4)):
        exact = (ja * ja + jb * jb) / (2 * (abs(ja) + abs(jb))) if ja * jb < 0 else 0.5 * abs(ja + jb)
        s = np.linspace(0, 1, 200001)
        assert abs(np.trapezoid(np.abs(ja + (jb - ja) * s), s) - exact) < 1e-8
        for q in (2, 3, 5):
            S = np.linspace(0, 1, q)
            w = np.full(q, 1.0 / (q - 1))
            w[[0, -1]] *= 0.5
            quad = w @ np.abs(ja + (jb - ja) * S)
            assert quad >= exact - 1e-12
            if ja * jb > 0:
                assert abs(quad - exact) < 1e-12


BEAM = ([[0, 0], [2, 0], [4, 0], [4, 1], [0, 1]], [[0, 0.5], [0, -1], [0, 0.5], [0, 0], [0, 0]])


@pytest.mark.parametrize("case", [SQUARE_SHEAR, TIE, BEAM])
def test_virial_identity_fixes_every_sign(case):
    """For ANY admissible P2 φ (random free values): the total Hessian measure over the closed domain
    (faces + interior creases + boundary members, each jump as j n nᵀ) equals ∮ ∇φʲ ⊗ n ds of the strip,
    and with Equ. (5) S = J (∇²φ) Jᵀ its stress integral is the virial Σ sym(x_i ⊗ f_i) of the loads
    (tension positive). Checks the Hessian, the jump orientation, the fixed boundary values and the
    strip data at once."""
    P, f = np.asarray(case[0], float), np.asarray(case[1], float)
    m, s = domain(P.tolist(), f.tolist(), 250)
    pb = build_p2_problem(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s)
    phi = pb.phi_full(np.random.default_rng(3).normal(size=len(pb.free)))
    a, b, c = pb.hessian(phi)
    M = np.array([[pb.area @ a, pb.area @ b], [pb.area @ b, pb.area @ c]])
    ev = pb.X[pb.edges[:, 1]] - pb.X[pb.edges[:, 0]]
    nrm = np.c_[ev[:, 1], -ev[:, 0]] / np.linalg.norm(ev, axis=1)[:, None]
    nq = nrm[pb.jedge]
    M += np.einsum("q,qi,qj->ij", pb.jw * pb.jumps(phi), nq, nq)
    M *= pb.Fs * pb.L  # N*m
    R = np.zeros((2, 2))
    for k in range(len(P)):
        t = P[(k + 1) % len(P)] - P[k]
        R += np.outer(s["grad"][k], [t[1], -t[0]])
    assert np.abs(M - R).max() < 1e-9 * max(1.0, np.abs(R).max())
    vir = P.T @ f
    assert np.allclose(J @ M @ J.T, 0.5 * (vir + vir.T), atol=1e-9)


def test_square_shear_exact_on_aligned_mesh_and_from_above_otherwise():
    """Square in shear (known Σ|f|ℓ = 2: a diagonal tie and a diagonal strut). On a mesh that has both
    diagonals as lines the P2 optimum is exactly 2, with jump +|f| on the tie (tension) and −|f| on the
    strut; on unstructured meshes it is an upper bound that decreases under refinement."""
    m, P = rect_mesh(1.0, 1.0, 6, 6)
    strip = airy_strip(P, np.asarray(SQUARE_SHEAR[1], float))
    r = solve_plane_p2(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], strip)
    assert abs(r["target_n_m"] - 2.0) < 1e-5
    pb = r["problem"]
    Xa = pb.X * pb.L + pb.origin
    e0, e1 = Xa[pb.edges[:, 0]], Xa[pb.edges[:, 1]]
    tie = (np.abs(e0[:, 0] - e0[:, 1]) < 1e-9) & (np.abs(e1[:, 0] - e1[:, 1]) < 1e-9)
    strut = (np.abs(e0.sum(1) - 1) < 1e-9) & (np.abs(e1.sum(1) - 1) < 1e-9)
    jm = r["jump"].mean(1)  # N, per edge
    fmag = np.sqrt(0.5)
    assert np.allclose(jm[tie], fmag, atol=1e-4) and np.allclose(jm[strut], -fmag, atol=1e-4)
    # unstructured meshes: an upper bound; under NESTED refinement (each triangle split in 4, so the
    # coarse P2 space is contained in the fine one) the optimum cannot increase
    mm, s = domain(*SQUARE_SHEAR, 200)
    vals = []
    for _ in range(2):
        r = solve_plane_p2(mm["V"], mm["F"], mm["boundary_vertex"], mm["vertex_edge"], s)
        vals.append(r["target_n_m"])
        mm = red_refine(mm, r["problem"])
    assert vals[0] >= 2.0 - 1e-6 and vals[1] >= 2.0 - 1e-6
    assert vals[1] <= vals[0] + 1e-6


def test_square_shear_exact_on_crease_conforming_unstructured_mesh():
    """BoundaryInput's creases="corner_diagonals" puts the square's diagonals into an unstructured
    Triangle mesh: the P2 space then holds the exact optimum (tie + strut), Σ|f|ℓ = 2 up to the conic
    solver's tolerance, where the plain mesh of the same size is several % above."""
    b = make_boundary(SQUARE_SHEAR[0], forces=SQUARE_SHEAR[1])
    s = airy_strip(b["polygon"], b["forces"])
    vals = {}
    for cr in (None, "corner_diagonals"):
        m = triangulate_domain(b, target_vertices=300, creases=cr)
        vals[cr] = solve_plane_p2(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s)["target_n_m"]
    assert abs(vals["corner_diagonals"] - 2.0) < 1e-5
    assert vals[None] > 2.03


def test_tie_sign_convention():
    """Two opposite forces pulling apart: one bar in tension along x, Σ|f|ℓ = 2; the faces near the axis
    carry sigma1 > 0 along x (dir = J e1 of the Hessian eigenvector), or the bar is a crease of jump
    +1 along mesh edges; either way the tension part of the target is the bar's 2."""
    m, s = domain(*TIE, 500)
    r = solve_plane_p2(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s)
    # an upper bound (the bar is smeared where the axis is not a mesh line)
    assert 2.0 - 1e-6 <= r["target_n_m"] < 2.0 * 1.1
    pb = r["problem"]
    tension = (np.abs(pb.area) @ (np.maximum(r["sigma1"], 0) + np.maximum(r["sigma2"], 0))) * pb.L ** 2 \
        + pb.jw @ np.maximum(r["jump"].ravel(), 0) * pb.L
    compression = (np.abs(pb.area) @ (np.maximum(-r["sigma1"], 0) + np.maximum(-r["sigma2"], 0))) * pb.L ** 2 \
        + pb.jw @ np.maximum(-r["jump"].ravel(), 0) * pb.L
    assert tension > 0.95 * r["target_n_m"] and compression < 0.05 * r["target_n_m"]


def test_uniform_tension_upper_bound():
    """Rectangle in uniform uniaxial tension (lumped loads): Σ|f|ℓ = σWH by hand; the P2 optimum is an
    upper bound (its six horizontal bars are smeared where they are not mesh lines: ~5 % at 600 vertices)."""
    ys = np.linspace(0, 1.0, 6)
    trib = np.full(6, 0.2)
    trib[[0, -1]] /= 2
    P = [[2.0, y] for y in ys] + [[0, y] for y in ys[::-1]]
    f = [[t, 0] for t in trib] + [[-t, 0] for t in trib[::-1]]
    m, s = domain(P, f, 600)
    r = solve_plane_p2(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s)
    assert 2.0 - 1e-6 <= r["target_n_m"] < 2.0 * 1.08
    assert r["status"] == "optimal"
    # convex solve and the reported parts agree
    pb = r["problem"]
    _, info = solve_p2_convex(pb)
    assert abs(info["target"] * pb.Fs * pb.L - r["target_n_m"]) < 1e-6


def test_conic_solver_failure_falls_back_or_is_an_error(monkeypatch):
    """A solver that fails (here SCIPY, which has no second-order cones: cvxpy raises SolverError) falls back
    to Clarabel with other settings, with the same optimum; when every attempt fails the solve raises a
    RuntimeError naming each attempt, and FormStressOptimize turns it into a NodeError naming the node."""
    import cvxpy as cp

    from nodegraph.errors import NodeError
    from nodegraph.testing import run_node
    from nodes.airy import AiryStrip
    from nodes.boundary import BoundaryInput
    from nodes.formstress.node import FormStressOptimize

    b = make_boundary(SQUARE_SHEAR[0], forces=SQUARE_SHEAR[1])
    s = airy_strip(b["polygon"], b["forces"])
    m = triangulate_domain(b, target_vertices=200, creases="corner_diagonals")
    pb = build_p2_problem(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s)
    _, info = solve_p2_convex(pb, solver="SCIPY")
    assert info["solver"] == "CLARABEL" and info["n_solver_attempts"] == 2
    assert abs(info["target"] * pb.Fs * pb.L - 2.0) < 1e-5
    with pytest.raises(RuntimeError, match="conic solve failed: SCIPY"):
        solve_p2_convex(pb, solver="SCIPY", fallbacks=())

    def fail(self, *a, **k):
        raise cp.error.SolverError("Solver 'CLARABEL' failed.")

    monkeypatch.setattr(cp.Problem, "solve", fail)
    bo, _ = run_node(BoundaryInput, params={"polygon": SQUARE_SHEAR[0], "forces": SQUARE_SHEAR[1],
                                             "target_vertices": 200})
    st, _ = run_node(AiryStrip, inputs={"boundary": bo["boundary"]})
    with pytest.raises(NodeError, match="conic solve failed"):
        run_node(FormStressOptimize, inputs={"mesh": bo["mesh"], "boundary": bo["boundary"], "strip": st["strip"]},
                 params={"mode": "plane", "solver": "convex", "discretization": "p2"})


def test_hexagon_in_radial_tension_on_corner_diagonals():
    """A regular hexagon (circumradius 1 m) pulled outward at its corners by 1 N: the ring of edge ties
    carries it, each tie T with 2 T cos 60 = 1, Σ|f|ℓ = 6 × 1 N × 1 m (the spokes to the centre give the same
    6, a degenerate optimum: Clarabel failed on it with the creased mesh before its input was cleaned)."""
    th = np.arange(6) * np.pi / 3
    H = np.c_[np.cos(th), np.sin(th)]
    b = make_boundary(H.tolist(), forces=H.tolist())
    s = airy_strip(b["polygon"], b["forces"])
    m = triangulate_domain(b, target_vertices=400, creases="corner_diagonals")
    r = solve_plane_p2(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s)
    assert abs(r["target_n_m"] - 6.0) < 1e-5
