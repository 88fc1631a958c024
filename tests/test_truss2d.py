"""TrussLP: least-volume member forces on a fixed 2D truss and the geometry optimization (step 4),
checked on cases solved by hand, against finite differences and by independent equilibrium sums."""
import numpy as np
import pytest

from nodegraph.errors import NodeError
from nodegraph.testing import run_node
from nodes.boundary import make_boundary
from nodes.planarize_check import equilibrium_residuals
from nodes.truss2d import (
    TrussLP,
    _fold_jacobians,
    _lp,
    boundary_glide,
    cell_diagonals,
    equilibrium_operator,
    geometric_stiffness,
    merge_coincident_vertices,
    min_volume_forces,
    optimize_truss_geometry,
    volume_gradient,
)


def test_two_opposite_forces_one_bar():
    # a tie of length d = 2 m pulled by F = 3 N at each end: f = +3 N (tension), sum |f| l = F d
    V = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 1.0]])
    E = np.array([[0, 1], [1, 2], [2, 0]])
    loads = np.array([[-3.0, 0.0], [3.0, 0.0], [0.0, 0.0]])
    f, fl, res = min_volume_forces(V, E, loads)
    assert f == pytest.approx([3.0, 0.0, 0.0], abs=1e-9)
    assert fl == pytest.approx(6.0)
    assert res < 1e-9


def test_pushing_gives_compression():
    V = np.array([[0.0, 0.0], [2.0, 0.0]])
    f, _, _ = min_volume_forces(V, np.array([[0, 1]]), np.array([[3.0, 0.0], [-3.0, 0.0]]))
    assert f[0] == pytest.approx(-3.0)


def test_two_bar_truss_statically_determinate():
    # apex load P down at (0, h), supports modelled by reaction loads at (+-a, 0): each bar carries
    # the compression P / (2 sin alpha); Maxwell: sum f l = sum p . x is fixed for determinate trusses
    a, h, P = 3.0, 4.0, 10.0
    V = np.array([[-a, 0.0], [a, 0.0], [0.0, h]])
    E = np.array([[0, 2], [1, 2], [0, 1]])
    loads = np.array([[0.0, P / 2], [0.0, P / 2], [0.0, -P]])  # with a tie 0-1 the truss is stable
    f, fl, _ = min_volume_forces(V, E, loads)
    L = np.hypot(a, h)
    N = P / 2 * L / h
    assert f[:2] == pytest.approx([-N, -N], rel=1e-9)
    assert f[2] == pytest.approx(N * a / L, rel=1e-9)  # the tie takes the horizontal thrust
    assert fl == pytest.approx(2 * N * L + N * a / L * 2 * a)


def test_redundant_truss_picks_the_shorter_load_path():
    # a load carried to a support either directly (one bar) or around (two bars): the LP takes the direct
    V = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.5]])
    E = np.array([[0, 1], [0, 2], [2, 1]])
    loads = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    f, fl, _ = min_volume_forces(V, E, loads)
    assert fl == pytest.approx(1.0) and abs(f[1]) < 1e-9 and abs(f[2]) < 1e-9


def test_equilibrium_operator_by_finite_work():
    # virtual work: the resultant on the vertices of member forces f, dotted with a displacement field u,
    # equals -sum f * (elongation rate of each member)
    rng = np.random.default_rng(1)
    V = rng.random((6, 2))
    E = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 0], [0, 3]])
    B, ell = equilibrium_operator(V, E)
    f, u = rng.standard_normal(len(E)), rng.standard_normal((6, 2))
    h = 1e-7
    elong = (np.linalg.norm((V + h * u)[E[:, 1]] - (V + h * u)[E[:, 0]], axis=1) - ell) / h
    assert (B @ f) @ u.ravel() == pytest.approx(-f @ elong, rel=1e-5)


def test_node_replaces_forces_and_reports_volume():
    V = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    E = np.array([[0, 1], [1, 2], [2, 0]])
    s = {"V": V, "edges": E, "axial_force": np.array([1.0, 2.0, 2.0]),
         "vertex_load": np.array([[-3.0, 0, 0], [3, 0, 0], [0, 0, 0]]),
         "face_vertices": np.array([0, 1, 2]), "face_offsets": np.array([0, 3]), "supported": np.zeros(3, bool)}
    out, m = run_node(TrussLP, inputs={"structure": s}, params={"allowable_stress_pa": 2.0})
    assert out["structure"]["axial_force"] == pytest.approx([3.0, 0.0, 0.0], abs=1e-9)
    assert m["sum_abs_f_l_n_m"] == pytest.approx(6.0) and m["volume_m3"] == pytest.approx(3.0)
    assert m["equilibrium_residual_rel_max"] < 1e-12
    s3 = dict(s, V=V + [0, 0, 1.0])
    with pytest.raises(NodeError, match="planar"):
        run_node(TrussLP, inputs={"structure": s3})
    # a load the truss cannot carry (perpendicular to a lone bar)
    s4 = dict(s, V=V[:2], edges=E[:1], vertex_load=np.array([[0, 1.0, 0], [0, -1.0, 0]]))
    with pytest.raises(NodeError, match="no member forces"):
        run_node(TrussLP, inputs={"structure": s4})


def test_cell_diagonals_let_the_lp_take_the_direct_path():
    # one unit quad cell in pure shear at its corners (tension along one diagonal, compression along the
    # other): the four sides alone cannot carry it; with the cell's diagonals the optimum is the X, sum 2
    V = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    E = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    fv, fo = np.arange(4), np.array([0, 4])
    assert np.array_equal(cell_diagonals(fv, fo, E), [[0, 2], [1, 3]])
    loads = np.array([[-0.5, -0.5, 0], [-0.5, 0.5, 0], [0.5, 0.5, 0], [0.5, -0.5, 0]])
    s = {"V": V, "edges": E, "axial_force": np.zeros(4), "vertex_load": loads, "face_vertices": fv, "face_offsets": fo}
    with pytest.raises(NodeError, match="no member forces"):
        run_node(TrussLP, inputs={"structure": s})
    out, m = run_node(TrussLP, inputs={"structure": s}, params={"add_cell_diagonals": True})
    assert m["sum_abs_f_l_n_m"] == pytest.approx(2.0)
    assert m["n_diagonals_used"] == 2 and m["equilibrium_residual_rel_max"] < 1e-12
    f = dict(zip(map(tuple, out["structure"]["edges"].tolist()), out["structure"]["axial_force"]))
    assert f[(0, 2)] == pytest.approx(np.sqrt(0.5)) and f[(1, 3)] == pytest.approx(-np.sqrt(0.5))


# --- geometry optimization (the paper's step 4: node positions and forces) -------------------------------


def _grid(k, jitter, seed):
    """A k x k quad grid of the unit square, interior vertices jittered by ``jitter`` cells, with the
    members (sides of the cells) and the faces (counter-clockwise, flat storage)."""
    x = np.linspace(0.0, 1.0, k + 1)
    X = np.stack(np.meshgrid(x, x, indexing="xy"), -1).reshape(-1, 2)
    idx = np.arange((k + 1) ** 2).reshape(k + 1, k + 1)  # idx[row = y, col = x]
    inner = (X[:, 0] > 0) & (X[:, 0] < 1) & (X[:, 1] > 0) & (X[:, 1] < 1)
    X[inner] += jitter / k * np.random.default_rng(seed).uniform(-1, 1, (int(inner.sum()), 2))
    F = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    E = np.unique(np.sort(np.stack([F, np.roll(F, -1, axis=1)], -1).reshape(-1, 2), axis=1), axis=0)
    return X, E, F.ravel(), np.arange(0, F.size + 1, 4), idx


def _shear_loads(n, idx, k):
    p = np.zeros((n, 2))
    # tension along the diagonal (0,0)-(1,1), compression along (1,0)-(0,1) (bench case square_shear)
    p[idx[0, 0]], p[idx[0, k]] = [-0.5, -0.5], [-0.5, 0.5]
    p[idx[k, k]], p[idx[k, 0]] = [0.5, 0.5], [0.5, -0.5]
    return p


def _tripod():
    """Loads at A, B, C (fixed) and a free unloaded vertex D joined to all three, with the sides AB and BC:
    statically determinate (m = 2n - 3), every member loaded for these loads, so V(x_D) is smooth."""
    V = np.array([[0.0, 0.0], [2.0, 0.2], [0.9, 1.7], [0.8, 0.6]])
    E = np.array([[0, 3], [1, 3], [2, 3], [0, 1], [1, 2]])
    p = np.array([[-1.0, -0.3], [1.2, -0.5], [0.0, 0.0]])
    p = np.r_[p[:2], [-(p[0] + p[1])], [[0.0, 0.0]]]
    # remove the net moment by adjusting C's load along x (keeps sum zero with A)
    m = float(np.sum(V[:3, 0] * p[:3, 1] - V[:3, 1] * p[:3, 0]))
    p[2, 0] += m / V[2, 1]
    p[0, 0] -= m / V[2, 1]
    assert abs(np.sum(V[:, 0] * p[:, 1] - V[:, 1] * p[:, 0])) < 1e-12 and np.abs(p.sum(0)).max() < 1e-12
    return V, E, p


def test_volume_gradient_matches_finite_differences_of_the_lp_optimum():
    V, E, p = _tripod()
    f, _, lam, _ = _lp(V, E, p.ravel())
    assert np.all(np.abs(f) > 1e-3)  # non-degenerate: V is differentiable here
    g = volume_gradient(V, E, f, lam)
    h = 1e-6
    for c in range(2):
        dx = np.zeros_like(V)
        dx[3, c] = h
        fd = (_lp(V + dx, E, p.ravel())[1] - _lp(V - dx, E, p.ravel())[1]) / (2 * h)
        assert g[3, c] == pytest.approx(fd, rel=1e-6, abs=1e-8)


def test_geometric_stiffness_is_the_jacobian_of_the_resultants():
    rng = np.random.default_rng(3)
    V = rng.random((7, 2))
    E = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 0], [0, 3], [2, 5]])
    f = rng.standard_normal(len(E))
    G = geometric_stiffness(V, E, f).toarray()
    h = 1e-6
    for k in range(V.size):
        dx = np.zeros(V.size)
        dx[k] = h
        Bp, _ = equilibrium_operator(V + dx.reshape(-1, 2), E)
        Bm, _ = equilibrium_operator(V - dx.reshape(-1, 2), E)
        assert G[:, k] == pytest.approx((Bp @ f - Bm @ f) / (2 * h), abs=1e-7)


def test_fold_jacobians_by_finite_differences():
    X, _, fv, fo, _ = _grid(3, 0.3, 0)
    Dc, Da, _, a0 = _fold_jacobians(X, fv, fo)
    assert np.all(a0 > 0) and a0.sum() == pytest.approx(2.0)  # twice the unit square's area
    du = np.random.default_rng(1).standard_normal(X.shape)
    h = 1e-6
    _, _, cp, ap = _fold_jacobians(X + h * du, fv, fo)
    _, _, cm, am = _fold_jacobians(X - h * du, fv, fo)
    assert Dc @ du.ravel() == pytest.approx((cp - cm) / (2 * h), abs=1e-8)
    assert Da @ du.ravel() == pytest.approx((ap - am) / (2 * h), abs=1e-8)


def test_net_alone_is_a_mechanism_that_does_not_carry_the_shear():
    # the loads do work on the grid's mechanisms (2n - m - 3 > 0): no forces balance them on the net
    X, E, _, _, idx = _grid(4, 0.2, 2)
    p = _shear_loads(len(X), idx, 4)
    assert 2 * len(X) - len(E) - 3 > 0
    with pytest.raises(ValueError, match="no member forces"):
        min_volume_forces(X, E, p)


@pytest.mark.parametrize("method", ["slp", "gradient"])
def test_jittered_square_in_shear_reaches_the_michell_optimum(method):
    # pure shear at the corners of the unit square: the optimum is a diagonal tie and strut, Σ|f|ℓ = 2.
    # On a jittered grid the cell diagonals do not line up; the geometry optimization straightens them.
    k = 4
    X, E0, fv, fo, idx = _grid(k, 0.25, 5)
    p = _shear_loads(len(X), idx, k)
    E = np.r_[E0, cell_diagonals(fv, fo, E0)]
    P = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    corner, glide = boundary_glide(X, fv, fo, P)
    assert corner.sum() == 4 and np.sum(glide >= 0) == 4 * k
    fixed = corner | (np.linalg.norm(p, axis=1) > 0)
    v0 = min_volume_forces(X, E, p)[1]
    assert v0 > 2.02
    Y, f, hist = optimize_truss_geometry(X, E, p, fixed, polygon=P, glide_edge=glide, face_vertices=fv,
                                         face_offsets=fo, iterations=150 if method == "slp" else 300, method=method)
    ell = np.linalg.norm(Y[E[:, 1]] - Y[E[:, 0]], axis=1)
    assert hist["volume"][-1] == pytest.approx(float(np.sum(np.abs(f) * ell)))
    assert np.all(np.diff(hist["volume"]) < 0)  # only decreases are accepted
    assert hist["volume"][-1] == pytest.approx(2.0, rel=2e-3 if method == "slp" else 1e-2)
    # equilibrium by independent code (nodes.planarize_check): sum of member forces at every vertex
    R = equilibrium_residuals(Y, E, f, np.c_[p, np.zeros(len(p))])
    assert np.abs(R).max() < 1e-8
    # corners fixed, boundary vertices on their polygon edge, no face folded
    assert np.array_equal(Y[fixed], X[fixed])
    on = glide >= 0
    a, b = P[glide[on]], P[(glide[on] + 1) % 4]
    d = Y[on] - a
    assert np.abs((b - a)[:, 0] * d[:, 1] - (b - a)[:, 1] * d[:, 0]).max() < 1e-12
    assert np.all(_fold_jacobians(Y, fv, fo)[3] > 0)


def test_a_sliver_face_of_zero_area_is_not_fold_checked():
    # a face of three (almost) collinear vertices, of area 4e-14 m² > 0 by rounding (vertices snapped onto
    # one line leave such faces): its area changes sign with any move at rounding level, so checking it
    # would reject good steps. It is not checked: the optimization runs exactly as without that face.
    k = 4
    X, E0, fv, fo, idx = _grid(k, 0.25, 5)
    a, b, c = idx[1, 1], idx[1, 2], idx[1, 3]
    d = X[c] - X[a]
    X[b] = 0.5 * (X[a] + X[c]) + 1e-13 * np.array([d[1], -d[0]]) / np.hypot(*d)
    p = _shear_loads(len(X), idx, k)
    E = np.r_[E0, cell_diagonals(fv, fo, E0)]
    P = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    corner, glide = boundary_glide(X, fv, fo, P)
    fixed = corner | (np.linalg.norm(p, axis=1) > 0)
    fv2, fo2 = np.r_[fv, a, b, c], np.r_[fo, fo[-1] + 3]
    assert 0 < _fold_jacobians(X, fv2, fo2)[3][-1] < 1e-13
    runs = [optimize_truss_geometry(X, E, p, fixed, polygon=P, glide_edge=glide, face_vertices=F, face_offsets=O,
                                    iterations=150) for F, O in ((fv, fo), (fv2, fo2))]
    (Y0, _, h0), (Y, f, h) = runs
    assert h["n_rejected_fold"] == 0 and h["volume"] == pytest.approx(h0["volume"], rel=1e-12)
    assert np.allclose(Y, Y0, rtol=0, atol=1e-12) and h["volume"][-1] == pytest.approx(2.0, rel=1e-6)
    assert np.abs(equilibrium_residuals(Y, E, f, np.c_[p, np.zeros(len(p))])).max() < 1e-8


@pytest.mark.parametrize("method", ["slp", "gradient"])
def test_two_opposite_forces_straighten_a_braced_rhombus(method):
    # P = 1 N pulls A and B apart (|AB| = 2 m); the truss is a rhombus A-D1-B-D2 with a strut D1-D2, D free:
    # the optimum is the straight tie, Σ|f|ℓ = P |AB| = 2 (a node reaches the line AB, the other chain unloaded)
    V = np.array([[0.0, 0], [2, 0], [1, 0.4], [1.1, -0.3]])
    E = np.array([[0, 2], [2, 1], [1, 3], [3, 0], [2, 3]])
    p = np.array([[-1.0, 0], [1, 0], [0, 0], [0, 0]])
    assert min_volume_forces(V, E, p)[1] > 2.4
    Y, f, hist = optimize_truss_geometry(V, E, p, np.array([1, 1, 0, 0], bool), iterations=200, move_limit=0.2,
                                         method=method)
    assert hist["volume"][-1] == pytest.approx(2.0, rel=1e-5)
    assert np.abs(equilibrium_residuals(Y, E, f, np.c_[p, np.zeros(4)])).max() < 1e-10
    l0, l1 = (np.linalg.norm(Z[E[:, 1]] - Z[E[:, 0]], axis=1) for Z in (V, Y))
    assert np.all(l1 >= np.minimum(0.5 * l0, 0.2 * l0.mean()) * (1 - 1e-12))  # the length floor held


def test_merge_coincident_vertices():
    X, E, fv, fo, _ = _grid(2, 0.0, 0)
    # a duplicate of vertex 4 (the centre) at the same place, joined to it; one face uses the duplicate
    X = np.r_[X, X[4:5] + 1e-13]
    fv = fv.copy()
    fv[fv == 4] = np.where(np.arange(np.sum(fv == 4)) == 0, 9, 4)
    E = np.r_[E, [[4, 9]]]
    E = np.where(E == 4, 4, E)
    rep, E2, fv2, fo2, kept = merge_coincident_vertices(X, E, fv, fo)
    assert rep[9] == 4 and np.all(rep[:9] == np.arange(9))
    assert not np.any(E2 == 9) and len(np.unique(np.sort(E2, axis=1), axis=0)) == len(E2)
    assert not np.any(fv2 == 9) and len(kept) == 4 and np.array_equal(fo2, fo)


def _square_in_shear_net(k=4):
    """A k x k quad net on the unit square with the shear couples at its corners, and its boundary."""
    X, E0, fv, fo, idx = _grid(k, 0.25, 5)
    p = _shear_loads(len(X), idx, k)
    s = {"V": np.c_[X, np.zeros(len(X))], "edges": E0, "axial_force": np.zeros(len(E0)),
         "vertex_load": np.c_[p, np.zeros(len(X))], "face_vertices": fv, "face_offsets": fo}
    b = make_boundary([[0, 0], [1, 0], [1, 1], [0, 1]], forces=[[-0.5, -0.5], [-0.5, 0.5], [0.5, 0.5], [0.5, -0.5]])
    return s, b, idx


def test_node_optimizes_geometry_with_the_boundary():
    k = 4
    s, b, idx = _square_in_shear_net(k)
    out, m = run_node(TrussLP, inputs={"structure": s, "boundary": b},
                      params={"add_cell_diagonals": True, "optimize_geometry": True, "geometry_iterations": 150})
    S = out["structure"]
    assert m["sum_abs_f_l_fixed_geometry_n_m"] > 2.02
    assert m["sum_abs_f_l_n_m"] == pytest.approx(2.0, rel=2e-3)
    assert m["equilibrium_residual_rel_max"] < 1e-10 and np.all(S["V"][:, 2] == 0.0)
    R = equilibrium_residuals(S["V"], S["edges"], S["axial_force"], S["vertex_load"])
    assert np.abs(R).max() < 1e-8
    # without the boundary every boundary vertex of the net is fixed: less freedom, no better optimum
    _, m2 = run_node(TrussLP, inputs={"structure": s},
                     params={"add_cell_diagonals": True, "optimize_geometry": True, "geometry_iterations": 150})
    assert m["sum_abs_f_l_n_m"] <= m2["sum_abs_f_l_n_m"] * (1 + 1e-9) < m2["sum_abs_f_l_fixed_geometry_n_m"]
    # a net alone (no diagonals) in shear is a mechanism: the node says so
    with pytest.raises(NodeError, match="mechanism"):
        run_node(TrussLP, inputs={"structure": s, "boundary": b}, params={"optimize_geometry": True})


def test_mechanism_report_counts_mechanisms_and_self_stresses():
    # a square of four bars is a mechanism (1 internal mode) without self-stress; one diagonal makes it
    # rigid and determinate; both diagonals add one self-stress. Shear at the corners works on the mode.
    from nodes.truss2d import mechanism_report

    V = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    E = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    p = np.array([[-0.5, -0.5], [-0.5, 0.5], [0.5, 0.5], [0.5, -0.5]])
    r = mechanism_report(V, E, p)
    assert (r["n_mechanisms"], r["n_self_stress"]) == (1, 0) and r["load_work"] > 0.5
    r = mechanism_report(V, np.r_[E, [[0, 2]]], p)
    assert (r["n_mechanisms"], r["n_self_stress"]) == (0, 0) and r["load_work"] < 1e-12
    assert mechanism_report(V, np.r_[E, [[0, 2], [1, 3]]], p)["n_self_stress"] == 1


# --- members inside the closed domain, corners exact, convergence (issue: any boundary) ------------------

L_POLY = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]])


def _l_grid(h=0.5):
    """A quad grid of spacing h over the L-shape L_POLY: vertices, members, faces."""
    xs = np.arange(0.0, 2.0 + 1e-9, h)
    X = np.array([(x, y) for y in xs for x in xs if not (x > 1 + 1e-9 and y > 1 + 1e-9)])
    idx = {tuple(np.round(p / h).astype(int)): i for i, p in enumerate(X)}
    faces = []
    for i, j in idx:
        q = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
        cx, cy = (i + 0.5) * h, (j + 0.5) * h
        if all(c in idx for c in q) and cx < 2 and cy < 2 and not (cx > 1 and cy > 1):
            faces.append([idx[c] for c in q])
    fv = np.concatenate(faces)
    fo = np.arange(0, 4 * len(faces) + 1, 4)
    E = np.unique(np.sort(np.c_[fv, np.asarray([f[(k + 1) % 4] for f in faces for k in range(4)])], axis=1), axis=0)
    return X, E, fv, fo, idx


def test_members_inside_and_outside_distance_on_the_l_shape():
    from nodes.truss2d import max_outside_distance, members_inside

    X = np.array([[2.0, 1.0], [1.0, 2.0], [0.0, 0.0], [1.0, 1.0], [2.0, 0.0]])
    E = np.array([[0, 1], [2, 3], [0, 3], [2, 4], [4, 1]])
    ins = members_inside(X, E, L_POLY)
    # (2,1)-(1,2) passes outside the re-entrant corner (1,1); (2,0)-(1,2) leaves through the edge y = 1
    assert ins.tolist() == [False, True, True, True, False]
    # outside (x > 1 and y > 1) a point is min(x - 1, y - 1) from the domain: on (1 + t, 2 - t) the maximum
    # is 1/2 (t = 1/2); on (2 - t, 2t) it is max min(1 - t, 2t - 1) = 1/3 (t = 2/3)
    assert max_outside_distance(X, E[:1], L_POLY) == pytest.approx(0.5, rel=1e-6)
    assert max_outside_distance(X, E[4:], L_POLY) == pytest.approx(1 / 3, rel=1e-3)
    assert max_outside_distance(X, E[1:4], L_POLY) == 0.0


def test_cell_diagonals_across_a_reentrant_corner_are_left_out():
    # one non-convex face: the whole L as a hexagon; loads pulling (2,1) and (1,2) apart along the line
    # between them. Its cell diagonals include (2,1)-(1,2), a straight tie of length sqrt(2) OUTSIDE the
    # domain (sum |f| l = sqrt(2) P); the node must carry the load inside, with a larger volume, and equal
    # the LP over the candidates that lie in the closed domain (the oracle's inside test, independent code)
    import shapely

    from nodes.oracle.layout import _inside, min_volume_fixed_topology

    P = 1000.0
    X = np.c_[L_POLY, np.zeros(6)]
    fv, fo = np.arange(6), np.array([0, 6])
    E = np.c_[np.arange(6), (np.arange(6) + 1) % 6]
    u = np.array([1.0, -1.0]) / np.sqrt(2)
    loads = np.zeros((6, 3))
    loads[2, :2], loads[4, :2] = P * u, -P * u
    s = {"V": X, "edges": E, "axial_force": np.zeros(6), "vertex_load": loads, "face_vertices": fv, "face_offsets": fo}
    b = make_boundary(L_POLY.tolist(), forces=(loads[:, :2]).tolist())
    # without the boundary the node does not know the domain: it takes the outside tie
    _, m0 = run_node(TrussLP, inputs={"structure": s}, params={"add_cell_diagonals": True})
    assert m0["sum_abs_f_l_n_m"] == pytest.approx(np.sqrt(2) * P, rel=1e-9)
    out, m = run_node(TrussLP, inputs={"structure": s, "boundary": b}, params={"add_cell_diagonals": True})
    S = out["structure"]
    assert m["max_outside_m"] == 0.0 and m["n_diagonals_outside"] == 3  # 2-4, 1-4 and 2-5
    poly = shapely.Polygon(L_POLY)
    shapely.prepare(poly)
    allpairs = np.c_[np.triu_indices(6, 1)]
    cand = allpairs[_inside(poly, L_POLY, allpairs)]
    _, ref = min_volume_fixed_topology(L_POLY, cand, loads[:, :2])
    assert m["sum_abs_f_l_n_m"] == pytest.approx(ref, rel=1e-9) and ref > 1.5 * np.sqrt(2) * P
    assert m["equilibrium_residual_rel_max_load"] < 1e-10
    assert np.all(members_inside_oracle(S["V"][:, :2], S["edges"]))


def members_inside_oracle(X, E, P=L_POLY):
    import shapely

    from nodes.oracle.layout import _inside

    poly = shapely.Polygon(P)
    shapely.prepare(poly)
    return _inside(poly, X, E)


def test_geometry_optimization_stays_in_the_l_shape():
    # a quad grid over the L with the tips (2,1) and (1,2) pulled apart: the shortest load path runs
    # outside across the re-entrant corner, so the free vertices would go there; they must not
    from nodes.truss2d import domain_rows, max_outside_distance

    X, E, fv, fo, idx = _l_grid(0.5)
    P = 1000.0
    u = np.array([1.0, -1.0]) / np.sqrt(2)
    loads = np.zeros((len(X), 3))
    loads[idx[(4, 2)], :2], loads[idx[(2, 4)], :2] = P * u, -P * u
    s = {"V": np.c_[X, np.zeros(len(X))], "edges": E, "axial_force": np.zeros(len(E)), "vertex_load": loads,
         "face_vertices": fv, "face_offsets": fo}
    forces = np.zeros((6, 2))
    forces[2], forces[4] = P * u, -P * u
    b = make_boundary(L_POLY.tolist(), forces=forces.tolist())
    out, m = run_node(TrussLP, inputs={"structure": s, "boundary": b},
                      params={"add_cell_diagonals": True, "optimize_geometry": True})
    S = out["structure"]
    assert m["max_outside_m"] == 0.0 and np.all(members_inside_oracle(S["V"][:, :2], S["edges"]))
    assert m["sum_abs_f_l_n_m"] < m["sum_abs_f_l_fixed_geometry_n_m"]
    assert m["geometry_converged"] and not m.get("warnings")
    R = equilibrium_residuals(S["V"], S["edges"], S["axial_force"], S["vertex_load"])
    assert np.abs(R).max() < 1e-8 * P
    # the same optimization without the domain rows and check (boundary vertices fixed) leaves the domain
    fixed = np.zeros(len(X), bool)
    fixed[[idx[(4, 2)], idx[(2, 4)]]] = True
    fixed |= np.isin(np.arange(len(X)), [idx[c] for c in [(0, 0), (4, 0), (4, 2), (2, 2), (2, 4), (0, 4)]])
    from nodes.truss2d import cell_diagonals

    ED = np.r_[E, cell_diagonals(fv, fo, E)]
    Y, f, h = optimize_truss_geometry(X, ED, loads[:, :2], fixed, polygon=L_POLY, face_vertices=fv,
                                      face_offsets=fo, keep_inside=False)
    act = np.abs(f) > 1e-9 * np.abs(f).max()
    assert max_outside_distance(Y, ED[act], L_POLY) > 1e-3
    # near the re-entrant corner (1,1) a vertex keeps the half-plane it lies deeper in: (0.9, 0.8) is 0.2
    # below y = 1 and 0.1 left of x = 1
    G, hh = domain_rows(np.array([[0.9, 0.8]]), np.zeros((0, 2), np.int64), np.array([True]), L_POLY, 0.5)
    assert G.shape[0] == 1 and G.toarray()[0].tolist() == [0.0, 1.0] and hh[0] == pytest.approx(0.2)  # y <= 1


def test_loaded_corner_off_by_a_millimetre_is_put_back():
    # Planarize holds the corners only up to its tolerance: a loaded corner 1 mm off its place gives the
    # loads a moment nothing balances (the LP is infeasible); with the boundary the node puts it back
    k = 4
    X, E0, fv, fo, idx = _grid(k, 0.0, 5)
    p = _shear_loads(len(X), idx, k)
    X = X.copy()
    X[idx[(k, k)]] += [1e-3, -0.7e-3]
    s = {"V": np.c_[X, np.zeros(len(X))], "edges": E0, "axial_force": np.zeros(len(E0)),
         "vertex_load": np.c_[p, np.zeros(len(X))], "face_vertices": fv, "face_offsets": fo}
    with pytest.raises(NodeError, match="no member forces"):
        run_node(TrussLP, inputs={"structure": s}, params={"add_cell_diagonals": True})
    b = make_boundary([[0, 0], [1, 0], [1, 1], [0, 1]], forces=[[-0.5, -0.5], [-0.5, 0.5], [0.5, 0.5], [0.5, -0.5]])
    out, m = run_node(TrussLP, inputs={"structure": s, "boundary": b}, params={"add_cell_diagonals": True})
    assert out["structure"]["V"][idx[(k, k)], :2].tolist() == [1.0, 1.0]
    assert m["snap_to_polygon_max_m"] == pytest.approx(np.hypot(1e-3, 0.7e-3), rel=1e-6)
    assert m["sum_abs_f_l_n_m"] == pytest.approx(2.0, rel=1e-9)  # the X of the square in shear


def test_geometry_budget_too_small_warns_and_default_converges():
    k = 4
    s, b, idx = _square_in_shear_net(k)
    prm = {"add_cell_diagonals": True, "optimize_geometry": True}
    _, m = run_node(TrussLP, inputs={"structure": s, "boundary": b}, params=dict(prm, geometry_iterations=2))
    assert not m["geometry_converged"] and m["geometry_stopped"] == "budget"
    assert len(m["warnings"]) == 1 and "budget" in m["warnings"][0]
    _, m = run_node(TrussLP, inputs={"structure": s, "boundary": b}, params=prm)
    assert m["geometry_converged"] and m["geometry_stopped"] in ("stationary", "radius", "stalled")
    assert m["geometry_proposals"] < 400 and not m.get("warnings")
    assert m["sum_abs_f_l_n_m"] == pytest.approx(2.0, rel=2e-3)


@pytest.mark.parametrize("seed", [0, 6])  # both non-convex
def test_random_polygons_triangle_net_inside_and_in_equilibrium(seed):
    # random (non-)convex polygons with nearly straight corners and short edges, a coarse triangle net of
    # the domain (rigid, no diagonals needed), loads at the corners: every member in the closed domain,
    # equilibrium to 1e-8 of the largest load, corners exactly on the polygon, not worse than the LP
    # at the start geometry
    from random_polygons import random_truss_case

    from nodes.boundary import triangulate_domain
    from nodes.truss2d import max_outside_distance

    P, f, info = random_truss_case(seed)
    b = make_boundary(P.tolist(), forces=f.tolist())
    mesh = triangulate_domain(b, target_vertices=60)
    F = mesh["F"]
    E = np.unique(np.sort(np.r_[F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1), axis=0)
    loads = np.zeros((len(mesh["V"]), 3))
    corner = np.flatnonzero(mesh["vertex_corner"] >= 0)
    loads[corner, :2] = b["forces"][mesh["vertex_corner"][corner]]
    s = {"V": np.c_[mesh["V"][:, :2], np.zeros(len(mesh["V"]))], "edges": E, "axial_force": np.zeros(len(E)),
         "vertex_load": loads, "face_vertices": F.ravel(), "face_offsets": np.arange(0, 3 * len(F) + 1, 3)}
    out, m = run_node(TrussLP, inputs={"structure": s, "boundary": b},
                      params={"optimize_geometry": True, "geometry_iterations": 15})
    S = out["structure"]
    # (exact shapely covers fails by rounding on members along the edges: the distance is the measure)
    assert max_outside_distance(S["V"], S["edges"], b["polygon"]) <= 1e-12
    R = equilibrium_residuals(S["V"], S["edges"], S["axial_force"], S["vertex_load"])
    assert np.abs(R).max() <= 1e-8 * np.abs(f).max()
    assert np.array_equal(S["V"][corner, :2], b["polygon"][mesh["vertex_corner"][corner]])
    assert m["sum_abs_f_l_n_m"] <= m["sum_abs_f_l_fixed_geometry_n_m"] * (1 + 1e-9)


def test_domain_rows_member_linearization_by_finite_differences():
    # the member row near a re-entrant corner c: w = (x_j - x_i) x (c - x_i); the row's coefficients are
    # -σ ∂w/∂x (G δx <= h), checked against central differences of w
    from nodes.truss2d import domain_rows

    X = np.array([[0.5, 1.3], [1.4, 0.7]])   # a member passing below-left of the corner (1, 1)
    E = np.array([[0, 1]])
    G, h = domain_rows(X, E, np.array([False, False]), L_POLY, 1.0, member_movable=np.array([True, True]))
    assert G.shape[0] == 1
    c = L_POLY[3]

    def w(x):
        Y = x.reshape(2, 2)
        d, u = Y[1] - Y[0], c - Y[0]
        return d[0] * u[1] - d[1] * u[0]

    x0 = X.ravel()
    g = np.array([(w(x0 + 1e-6 * e) - w(x0 - 1e-6 * e)) / 2e-6 for e in np.eye(4)])
    sig = np.sign(w(x0))
    assert G.toarray()[0] == pytest.approx(-sig * g, abs=1e-8)
    assert h[0] == pytest.approx(sig * w(x0), rel=1e-12)  # margin 0: the corner may come up to the line


def test_near_members_reach_the_michell_x_at_fixed_jittered_nodes():
    # a jittered 2 x 2 net of the square in shear with cell diagonals, geometry fixed: above the optimum 2;
    # the local ground structure within 3 mean member lengths holds the corner-to-corner X (length √2
    # each, through the jittered centre only if it is on it: it is not, so the X is two straight members)
    X, E0, fv, fo, idx = _grid(2, 0.25, 5)
    p = _shear_loads(len(X), idx, 2)
    s = {"V": np.c_[X, np.zeros(len(X))], "edges": E0, "axial_force": np.zeros(len(E0)),
         "vertex_load": np.c_[p, np.zeros(len(X))], "face_vertices": fv, "face_offsets": fo}
    b = make_boundary([[0, 0], [1, 0], [1, 1], [0, 1]], forces=[[-0.5, -0.5], [-0.5, 0.5], [0.5, 0.5], [0.5, -0.5]])
    _, m0 = run_node(TrussLP, inputs={"structure": s, "boundary": b}, params={"add_cell_diagonals": True})
    assert m0["sum_abs_f_l_n_m"] > 2.01 and m0["n_extra_members_used"] == 0
    out, m = run_node(TrussLP, inputs={"structure": s, "boundary": b},
                      params={"add_cell_diagonals": True, "extra_members_radius": 3.0})
    assert m["sum_abs_f_l_n_m"] == pytest.approx(2.0, rel=1e-9) and m["n_extra_members_used"] == 2
    assert m["sum_abs_f_l_before_extra_n_m"] == pytest.approx(m0["sum_abs_f_l_n_m"], rel=1e-12)
    S = out["structure"]
    R = equilibrium_residuals(S["V"], S["edges"], S["axial_force"], S["vertex_load"])
    assert np.abs(R).max() < 1e-12 and m["max_outside_m"] <= 1e-12


def test_coincident_nodes_are_welded_into_one_joint():
    """Two nodes at one point, each with its own members and load, become one joint: the members and the
    load move to the lower index, a member doubled by the merge carries the sum, and equilibrium holds."""
    from nodes.truss2d import weld_coincident_nodes

    # a tie 0-1 pulled by +-F, split at its middle into two coincident nodes 1 and 2 (members 0-1, 2-3),
    # plus members 1-3 and 2-3 that become one pair after the merge; the group {1, 2} is in equilibrium
    # as a whole, not each node alone
    X = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    E = np.array([[0, 1], [2, 3], [1, 3], [2, 3]])
    f = np.array([5.0, 2.0, 2.5, 0.5])
    loads = np.array([[-5.0, 0.0], [0.0, 0.0], [0.0, 0.0], [5.0, 0.0]])
    E2, f2, l2, n = weld_coincident_nodes(X, E, f, loads, 1e-9)
    assert n == 1 and not np.any(E2 == 2)
    pairs = {tuple(sorted(e)): x for e, x in zip(E2.tolist(), f2)}
    assert pairs == {(0, 1): 5.0, (1, 3): 5.0}
    B, _ = equilibrium_operator(X, E2)
    assert np.abs((B @ f2).reshape(-1, 2) + l2).max() < 1e-12
    # nothing within the tolerance: unchanged
    E3, f3, l3, n3 = weld_coincident_nodes(X + np.array([[0, 0], [0, 0], [1e-6, 0], [0, 0]]), E, f, loads, 1e-9)
    assert n3 == 0 and E3 is E and f3 is f


def test_far_members_by_duals_reach_the_ground_structure_of_the_truss_nodes():
    # the L-shape's grid with two opposite forces whose line of action cuts the re-entrant corner: the best
    # truss on these nodes goes around the corner with long members. Member adding by the LP's duals from
    # the net + cell diagonals ends at the optimum over ALL node pairs inside the L (one LP by the layout
    # oracle's independent code, pairs filtered by its own inside test).
    from nodes.oracle.layout import min_volume_fixed_topology
    from nodes.truss2d import add_members_by_duals

    X, E0, fv, fo, idx = _l_grid(0.25)
    p = np.zeros((len(X), 2))
    p[idx[(8, 2)]], p[idx[(2, 8)]] = [np.sqrt(0.5), -np.sqrt(0.5)], [-np.sqrt(0.5), np.sqrt(0.5)]
    E = np.r_[E0, cell_diagonals(fv, fo, E0)]
    f, v0, _ = min_volume_forces(X, E, p)
    E2, f2, v2, info = add_members_by_duals(X, E, f, v0, p, L_POLY)
    I, J = np.triu_indices(len(X), 1)
    allp = np.c_[I, J][members_inside_oracle(X, np.c_[I, J])]
    _, v_all = min_volume_fixed_topology(X, allp, p)
    assert v_all < 0.97 * v0  # long members pay here
    assert info["stopped"] in ("converged", "stalled") and info["n_offered"] < len(allp)
    assert v_all * (1 - 1e-9) <= v2 <= v_all * (1 + 1e-6)
    assert members_inside_oracle(X, E2).all()
    R = equilibrium_residuals(np.c_[X, np.zeros(len(X))], E2, f2, np.c_[p, np.zeros(len(p))])
    assert np.abs(R).max() < 1e-12


def test_welded_joint_at_a_loaded_corner_is_the_nearest_node_to_it():
    # the square in shear with a second vertex n at corner (0, 0) that carries the corner's load on its own
    # copies of the corner's two members, while the net's corner vertex lies 1e-15 m beside it: the two are
    # welded into one joint (the lower index), put on the corner's point, so that the corner's nearest truss
    # node is the joint that carries the load (checked with the user's loads at the nearest nodes).
    k = 4
    s, b, idx = _square_in_shear_net(k)
    V, E = s["V"].copy(), s["edges"]
    c, n = idx[0, 0], len(V)
    V[c, 0] = 1e-15
    s = dict(s, V=np.r_[V, [[0.0, 0.0, 0.0]]], edges=np.r_[E, [[n, idx[0, 1]], [n, idx[1, 0]]]],
             axial_force=np.zeros(len(E) + 2), vertex_load=np.r_[s["vertex_load"], s["vertex_load"][[c]]])
    s["vertex_load"][c] = 0.0
    out, m = run_node(TrussLP, inputs={"structure": s, "boundary": b}, params={"add_cell_diagonals": True})
    S = out["structure"]
    assert m["n_welded_nodes"] == 1 and not np.any(S["edges"] == n)
    assert S["V"][c].tolist() == S["V"][n].tolist() == [0.0, 0.0, 0.0]
    P, F = np.asarray(b["polygon"])[:, :2], np.asarray(b["forces"])[:, :2]
    X = S["V"][:, :2]
    R = np.zeros_like(X)
    d = X[S["edges"][:, 1]] - X[S["edges"][:, 0]]
    u = d / np.linalg.norm(d, axis=1)[:, None]
    np.add.at(R, S["edges"][:, 0], S["axial_force"][:, None] * u)
    np.add.at(R, S["edges"][:, 1], -S["axial_force"][:, None] * u)
    for pk, fk in zip(P, F):
        R[np.argmin(np.linalg.norm(X - pk, axis=1))] += fk
    assert np.abs(R).max() < 1e-12
