"""Planarize's least-distance projection (issue 6, "does not change the mesh much"): the Gauss-Newton
projection to the INPUT in a weighted metric, checked against closed forms and an independent KKT solve."""
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from nodes.planarize import PlanarizeOptions, planarize
from nodes.planarize.core import least_distance_projection
from nodes.planarize.synthetic import barrel_case
from nodes.planarize_check import equilibrium_residuals, face_planarity, lumped_loads
from nodes.solver import Constraint


def test_linear_constraint_gives_the_weighted_orthogonal_projection():
    # one linear constraint a.x = b: the nearest point in the metric M = diag(w) is
    # x = x0 + M^-1 a (b - a.x0) / (a^T M^-1 a) (Lagrange), reached in one step from any start
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=5), 0.7
    x0, start = rng.normal(size=5), rng.normal(size=5)
    w = rng.uniform(0.1, 3.0, size=5)
    con = Constraint("lin", lambda X: (np.array([a @ X - b]), sp.csr_matrix(a[None])), 1.0)
    X, hist = least_distance_projection([con], start, x0, w, iterations=3, tol=1e-14, damping=1e-10)
    expect = x0 + a / w * (b - a @ x0) / (a @ (a / w))
    assert np.allclose(X, expect, atol=1e-7)
    assert hist[-1] < 1e-8


def test_sphere_projection_is_radial():
    # |x|^2 = 1 with the identity metric: the nearest point to x0 is x0/|x0|; Gauss-Newton converges to it
    x0 = np.array([0.3, -1.4, 0.8])

    def fn(X):
        return np.array([X @ X - 1.0]), sp.csr_matrix(2.0 * X[None])

    X, hist = least_distance_projection([Constraint("sphere", fn, 1.0)], x0, x0, np.ones(3), iterations=30,
                                        tol=1e-10, damping=1e-10)
    assert np.allclose(X, x0 / np.linalg.norm(x0), atol=1e-8)
    assert hist[-1] < 1e-9 and len(hist) < 30


def _case():
    V, fv, fo, bnd, vs, B = barrel_case(nx=6, bump=0.03)
    kw = {"boundary_vertex": bnd, "vertex_support": vs, "polygon": B["polygon"], "polygon_z": B["z"]}
    return V, fv, fo, kw


def _check(out, fv, fo):
    P = lumped_loads(out["V"], fv, fo, out["edges"], 500.0, 165.0)
    R = equilibrium_residuals(out["V"], out["edges"], out["axial_force"], P)
    res = np.linalg.norm(R, axis=1)[~out["supported"]]
    assert res.max() < 1e-6 * np.linalg.norm(P, axis=1).sum()
    assert face_planarity(out["V"], fv, fo).max() < 5e-3


def test_nearest_projection_moves_less_than_gp_and_meets_the_constraints():
    V, fv, fo, kw = _case()
    near = planarize(V, fv, fo, **kw)                     # default: projection = "nearest"
    gp = planarize(V, fv, fo, opts=PlanarizeOptions(projection="gp"), **kw)
    for out in (near, gp):
        _check(out, fv, fo)
    mv_near = np.linalg.norm(near["V"] - V, axis=1)
    mv_gp = np.linalg.norm(gp["V"] - V, axis=1)
    assert mv_near.mean() <= mv_gp.mean()
    assert near["info"]["projection"] == "nearest" and near["info"]["nearest_iterations"] >= 1
    # a heavier support metric keeps the supported vertices closer to their input (they glide less)
    sup = near["supported"]
    stiff = planarize(V, fv, fo, opts=PlanarizeOptions(support_metric=100.0), **kw)
    _check(stiff, fv, fo)
    assert np.linalg.norm(stiff["V"] - V, axis=1)[sup].mean() <= mv_near[sup].mean() + 1e-12


def test_nearest_projection_agrees_with_an_independent_kkt_solve(monkeypatch):
    # the projection's fixed point is the nearest feasible point in the metric (vertices 1, the rest
    # aux_metric): compare the movement with a KKT Gauss-Newton iteration solved by SuperLU, written
    # here from scratch on the same constraint families (captured from planarize)
    from nodes.planarize import core

    V, fv, fo, kw = _case()
    cap = {}
    orig = core.least_distance_projection

    def spy(cons, X, X_ref, metric, **k):
        cap.update(cons=cons, X_ref=X_ref.copy(), metric=metric.copy())
        return orig(cons, X, X_ref, metric, **k)

    monkeypatch.setattr(core, "least_distance_projection", spy)
    out = planarize(V, fv, fo, opts=PlanarizeOptions(iterations=0, nearest_iterations=20), **kw)
    cons, X0, w = cap["cons"], cap["X_ref"], cap["metric"]
    X = X0.copy()
    for _ in range(20):
        ph = [(np.sqrt(c.weight) * p, np.sqrt(c.weight) * sp.csr_matrix(J)) for c in cons for p, J in [c.fn(X)]]
        phi = np.concatenate([p for p, _ in ph])
        J = sp.vstack([j for _, j in ph]).tocsr()
        K = sp.bmat([[sp.diags(w), J.T], [J, -1e-12 * sp.identity(J.shape[0])]]).tocsc()
        X = X + spl.splu(K).solve(np.r_[-w * (X - X0), -phi])[: len(X)]
    L = out["info"]["mean_edge_length_m"]
    n = len(V)
    move_kkt = np.linalg.norm(X[: 3 * n].reshape(n, 3) - X0[: 3 * n].reshape(n, 3), axis=1).mean() * L
    move = np.linalg.norm(out["V"] - V, axis=1).mean()
    assert move == pytest.approx(move_kkt, rel=0.05)


# --- robustness on meshes that do not follow the stress field (fig12's "B" meshes) -------------------

def _sine_dome(nx):
    """A 0-degree grid on a square fixed on all four edges (z = 0) under a sine dome: its corner cells have
    three supports in the plane z = 0 and an inner vertex above it."""
    from nodes.boundary import make_boundary
    from nodes.planarize.synthetic import grid_mesh
    a = 10.0
    V, fv, fo, bnd, _ = grid_mesh(nx, nx, a=a, b=a, kind="dome")
    V[:, 2] = 2.0 * np.sin(np.pi * V[:, 0] / a) * np.sin(np.pi * V[:, 1] / a)
    B = make_boundary([[0, 0], [a, 0], [a, a], [0, a]], z=0.0, support="fixed")
    vs = np.full(len(V), -1, np.int8)
    vs[bnd] = 2
    kw = {"boundary_vertex": bnd, "vertex_support": vs, "polygon": B["polygon"], "polygon_z": B["z"]}
    return V, fv, fo, kw


def test_support_plane_start_puts_the_inner_corner_vertex_into_the_supports_plane():
    from nodes.planarize.core import support_plane_start
    V, fv, fo, kw = _sine_dome(4)
    vs = kw["vertex_support"]
    V2, nmoved = support_plane_start(V, fv, fo, vs, 2.5)
    # the four corner cells each have 3 supports (z = 0) and one inner vertex with z > 0
    deg = np.diff(fo)
    nsup = np.add.reduceat((vs[fv] == 2).astype(int), fo[:-1])
    corner_cells = np.flatnonzero((deg == 4) & (nsup == 3))
    assert len(corner_cells) == 4 and nmoved == 4
    inner = np.unique([v for f in corner_cells for v in fv[fo[f]:fo[f + 1]] if vs[v] != 2])
    assert np.all(V[inner, 2] > 0.5) and np.allclose(V2[inner, 2], 0.0, atol=1e-12)
    changed = np.flatnonzero(np.any(V2 != V, axis=1))
    assert set(changed) == set(inner)                     # nothing else moves, x, y never
    assert np.array_equal(V2[:, :2], V[:, :2])
    # a tilted support plane z = 0.1 x + 0.2 y: the inner vertex lands on it
    Vt = V.copy()
    sup = vs == 2
    Vt[sup, 2] = 0.1 * Vt[sup, 0] + 0.2 * Vt[sup, 1]
    V3, _ = support_plane_start(Vt, fv, fo, vs, 2.5)
    assert np.allclose(V3[inner, 2], 0.1 * V3[inner, 0] + 0.2 * V3[inner, 1], atol=1e-12)
    # collinear supports (two of them coincide) do not fix a plane: unchanged
    Vc = V.copy()
    f0 = corner_cells[0]
    ids = fv[fo[f0]:fo[f0 + 1]]
    s = ids[vs[ids] == 2]
    Vc[s[1]] = Vc[s[0]]
    V4, _ = support_plane_start(Vc, fv, fo, vs, 2.5)
    inner0 = ids[vs[ids] != 2]
    assert np.allclose(V4[inner0], Vc[inner0])


def test_twisted_fixed_supports_collapse_boundary_members_unless_the_first_row_is_split():
    # the sine dome twists at its fixed edges near the corners (s_xy != 0 where s = 0 along the edge): the
    # boundary direction is asymptotic there and conjugate to no transversal direction, so first-row quads
    # cannot be planar; the projection meets the targets by sliding gliding support vertices onto each
    # other (collapsed members; one of the four is inside). Triangulating the first row removes the
    # obstruction.
    from nodes.planarize.topology import poly_topology
    V, fv, fo, kw = _sine_dome(8)
    vs = kw["vertex_support"]
    out = planarize(V, fv, fo, **kw)
    info = out["info"]
    assert info["meets_targets"] and not info["accepted"] and info["n_collapsed_members"] > 0
    assert len(info["attempts"]) > 1 and info["attempt_used"] == 1
    E = out["edges"]
    lo = np.linalg.norm(out["V"][E[:, 1]] - out["V"][E[:, 0]], axis=1)
    li = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    L = info["mean_edge_length_m"]
    coll = (lo < 1e-2 * L) & (li >= 1e-2 * L)
    assert coll.sum() == info["n_collapsed_members"]
    assert np.all(vs[E[coll]] == 2, axis=1).sum() >= coll.sum() // 2    # mostly along the supports
    single = planarize(V, fv, fo, opts=PlanarizeOptions(robust=False), **kw)     # the same first try
    assert np.array_equal(single["V"], out["V"])
    split = planarize(V, fv, fo, opts=PlanarizeOptions(split_boundary_cells="supported"), **kw)
    si = split["info"]
    assert si["accepted"] and si["n_collapsed_members"] == 0 and si["attempt_used"] == 1
    assert si["mean_movement_rel"] < 0.2 * info["mean_movement_rel"]     # measured 0.06 vs 1.01 L
    _check(split, split["face_vertices"], split["face_offsets"])
    n_members = len(poly_topology(split["face_vertices"], split["face_offsets"], len(V)).edges)
    assert n_members == len(E) + si["n_split_faces"]


def test_spacing_family_jacobian_and_constraint_at_the_solution():
    from nodes.planarize.families import spacing_family
    rng = np.random.default_rng(5)
    N = 6 * 3 + 4
    iV = np.arange(18).reshape(6, 3)
    E = np.array([[0, 1], [1, 2], [3, 4], [5, 0]])
    t = rng.normal(size=(4, 2))
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    gap = rng.uniform(0.1, 0.5, 4)
    fn = spacing_family(iV, E, t, gap, np.arange(18, 22), N)
    X = rng.normal(size=N)
    phi, J = fn(X)
    h = 1e-6
    Jfd = np.column_stack([(fn(X + h * np.eye(N)[k])[0] - fn(X - h * np.eye(N)[k])[0]) / (2 * h) for k in range(N)])
    assert np.allclose(J.toarray(), Jfd, atol=1e-8)
    d = X[iV[E[:, 1], :2]] - X[iV[E[:, 0], :2]]
    assert np.allclose(phi, np.sum(t * d, 1) - gap - X[18:22] ** 2)
    # at the solution of a split sine dome with boundary_spacing 0.5: every gliding boundary member keeps
    # half of its input length along its input direction
    V, fv, fo, kw = _sine_dome(8)
    out = planarize(V, fv, fo, opts=PlanarizeOptions(split_boundary_cells="supported", boundary_spacing=0.5), **kw)
    assert out["info"]["accepted"] and out["info"]["n_spacing_members"] > 0
    from nodes.planarize.topology import poly_topology
    top = poly_topology(out["face_vertices"], out["face_offsets"], len(V))
    bnd = kw["boundary_vertex"]
    be = top.edges[(top.edge_faces == 1) & bnd[top.edges[:, 0]] & bnd[top.edges[:, 1]]]
    din = V[be[:, 1], :2] - V[be[:, 0], :2]
    dout = out["V"][be[:, 1], :2] - out["V"][be[:, 0], :2]
    lin = np.linalg.norm(din, axis=1)
    along = np.sum(din / lin[:, None] * dout, axis=1)
    assert np.all(along >= 0.5 * lin - 1e-5)


# --- split_boundary_cells (design option, default off) -------------------------------------------------

def _polygon_area(P):
    return 0.5 * abs(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))


def test_split_faces_fans_from_the_shortest_diagonals_and_keeps_the_area():
    from nodes.planarize.topology import poly_topology, split_faces
    rng = np.random.default_rng(3)
    # a quad, a convex pentagon, a convex hexagon (random vertices on ellipses: the apex choice matters)
    # and a triangle
    faces, V = [], []
    for k, c in ((4, 0.0), (5, 3.0), (6, 6.0), (3, 9.0)):
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        ax = rng.uniform(0.5, 1.5, 2)                      # points on an ellipse: a convex polygon
        base = len(V)
        V += [[c + ax[0] * np.cos(ang[i]), ax[1] * np.sin(ang[i]), 0.1 * i] for i in range(k)]
        faces.append(list(range(base, base + k)))
    V = np.array(V)
    fv = np.concatenate(faces)
    fo = np.r_[0, np.cumsum([len(f) for f in faces])]
    sel = np.array([True, True, True, True])
    fv2, fo2, nsplit = split_faces(V, fv, fo, sel)
    assert nsplit == 3 and np.all(np.diff(fo2) == 3) and len(fo2) - 1 == 2 + 3 + 4 + 1
    m0 = len(poly_topology(fv, fo, len(V)).edges)
    m1 = len(poly_topology(fv2, fo2, len(V)).edges)
    assert m1 - m0 == 1 + 2 + 3                           # k - 3 diagonals per split face
    out = 0
    for ids in faces:
        k = len(ids)
        tris = [fv2[fo2[t]:fo2[t + 1]] for t in range(out, out + max(k - 2, 1))]
        out += max(k - 2, 1)
        area = sum(_polygon_area(V[t, :2]) for t in tris)
        assert np.isclose(area, _polygon_area(V[ids, :2]), rtol=1e-12)   # convex: the fan tiles the polygon
        if k >= 4:
            # independent reference: apex with the smallest total length of its k - 3 diagonals
            tot = [sum(np.linalg.norm(V[ids[a]] - V[ids[(a + j) % k]]) for j in range(2, k - 1)) for a in range(k)]
            apex = ids[int(np.argmin(tot))]
            assert all(apex in t for t in tris)


def test_split_boundary_cells_supported_triangulates_the_first_row_and_stays_in_equilibrium():
    from nodes.planarize.core import boundary_cells_to_split
    V, fv, fo, kw = _case()                               # barrel on two supported edges, 6 x 6 quads
    sel = boundary_cells_to_split(fv, fo, kw["vertex_support"], "supported")
    vs = kw["vertex_support"]
    touches = np.add.reduceat(((vs[fv] == 1) | (vs[fv] == 2)).astype(int), fo[:-1]) > 0
    assert np.array_equal(sel, touches) and sel.sum() == 2 * 6
    assert not boundary_cells_to_split(fv, fo, vs, "non_quads").any()      # all quads
    out = planarize(V, fv, fo, opts=PlanarizeOptions(split_boundary_cells="supported"), **kw)
    assert out["info"]["n_split_faces"] == 12
    deg = np.diff(out["face_offsets"])
    assert np.sum(deg == 3) == 24 and np.sum(deg == 4) == 36 - 12
    base = planarize(V, fv, fo, **kw)
    assert len(out["edges"]) == len(base["edges"]) + 12
    _check(out, out["face_vertices"], out["face_offsets"])
    with pytest.raises(ValueError):
        planarize(V, fv, fo, opts=PlanarizeOptions(split_boundary_cells="all"), **kw)


# --- proximal refinement of the least-distance step; faces around singular vertices (third round) ---------

def test_proximal_refinement_converges_to_the_weighted_projection():
    # the refined step solves the same damped normal equations: in the directions J does not see, each
    # refinement contracts y - y* by proximal / (damping w + proximal) (1 / (1 + w) for proximal = damping),
    # so with a linear constraint one step reaches the closed-form weighted projection
    # x0 + M^-1 a (b - a.x0) / (a^T M^-1 a) (up to the damping's O(damping) bias), from any start
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=6), -0.4
    x0, start = rng.normal(size=6), rng.normal(size=6)
    w = rng.uniform(0.5, 2.0, size=6)
    con = Constraint("lin", lambda X: (np.array([a @ X - b]), sp.csr_matrix(a[None])), 1.0)
    expect = x0 + a / w * (b - a @ x0) / (a @ (a / w))
    X, hist = least_distance_projection([con], start, x0, w, iterations=5, tol=1e-9, damping=1e-6,
                                        proximal=1e-6, refinements=100)
    assert np.allclose(X, expect, atol=1e-5) and hist[-1] < 1e-5
    # few refinements: not the projection after one step (the proximal term keeps y near y_0 = start - x0) ...
    X1, _ = least_distance_projection([con], start, x0, w, iterations=1, tol=0.0, damping=1e-10, proximal=1.0,
                                      refinements=1)
    assert np.linalg.norm(X1 - expect) > 1e-3
    # ... but the same fixed point after more steps; and a zero weight is allowed with proximal > 0 (the
    # proximal term makes the system definite): the constraint is met
    w0 = w.copy()
    w0[:2] = 0.0
    X2, _ = least_distance_projection([con], start, x0, w0, iterations=30, tol=1e-12, damping=1e-10,
                                       proximal=1e-3, refinements=20)
    assert abs(a @ X2 - b) < 1e-9


def test_vertex_only_distance_meets_the_targets_and_needs_the_proximal_step():
    from nodes.planarize.core import PlanarizeError
    V, fv, fo, kw = _case()
    with pytest.raises(PlanarizeError):
        planarize(V, fv, fo, opts=PlanarizeOptions(aux_metric=0.0), **kw)
    opts = PlanarizeOptions(aux_metric=0.0, nearest_proximal=1e-6, nearest_iterations=40)
    out = planarize(V, fv, fo, opts=opts, **kw)
    _check(out, fv, fo)
    assert out["info"]["accepted"] and out["info"]["attempt_used"] == 1
    assert out["info"]["nearest_rms_history"][-1] < 1e-5          # the projection itself reached the constraints
    base = planarize(V, fv, fo, **kw)
    # the distance without the force densities' share moves the vertices no more than the default
    assert out["info"]["mean_movement_rel"] <= base["info"]["mean_movement_rel"] * 1.02


def test_split_singular_faces_triangulates_the_star_of_the_singular_vertices():
    from nodegraph.testing import run_node
    from nodes.planarize import Planarize
    from nodes.planarize.core import singular_faces_to_split
    from nodes.planarize.synthetic import polymesh
    V, fv, fo, bnd, vs, B = barrel_case(nx=6, bump=0.03)
    sing = np.zeros(len(V), bool)
    sing[3 * 7 + 3] = True                              # the centre vertex of the 6 x 6 grid (index j*7+i)
    sel = singular_faces_to_split(fv, fo, sing)
    faces = np.flatnonzero(sel)
    assert len(faces) == 4 and all(3 * 7 + 3 in fv[fo[f]:fo[f + 1]] for f in faces)
    assert not singular_faces_to_split(fv, fo, None).any()
    kw = {"boundary_vertex": bnd, "vertex_support": vs, "polygon": B["polygon"], "polygon_z": B["z"]}
    out = planarize(V, fv, fo, singular=sing, opts=PlanarizeOptions(split_singular_faces=True), **kw)
    info = out["info"]
    assert info["n_split_faces"] == 4 and info["n_split_singular_faces"] == 4
    fv2, fo2 = out["face_vertices"], out["face_offsets"]
    assert len(fo2) - 1 == len(fo) - 1 + 4 and np.sum(np.diff(fo2) == 3) == 8
    plain = planarize(V, fv, fo, **kw)
    assert len(out["edges"]) == len(plain["edges"]) + 4  # one diagonal per quad
    _check(out, fv2, fo2)
    # together with the first-row split, faces counted once
    both = planarize(V, fv, fo, singular=sing,
                     opts=PlanarizeOptions(split_singular_faces=True, split_boundary_cells="supported"), **kw)
    first_row = planarize(V, fv, fo, opts=PlanarizeOptions(split_boundary_cells="supported"), **kw)
    assert both["info"]["n_split_faces"] == first_row["info"]["n_split_faces"] + 4
    # the node reads the PolyMesh's `singular` field
    mesh = dict(polymesh(V, fv, fo, bnd, vs), singular=sing)
    outs, metrics = run_node(Planarize, inputs={"mesh": mesh, "boundary": B}, params={"split_singular_faces": True})
    assert metrics["n_split_singular_faces"] == 4 and len(outs["structure"]["edges"]) == len(out["edges"])
    from nodes.planarize.core import PlanarizeError
    with pytest.raises(PlanarizeError):
        planarize(V, fv, fo, singular=sing[:-1], opts=PlanarizeOptions(split_singular_faces=True), **kw)


def test_the_retries_change_only_projection_and_iterations_of_the_options(monkeypatch):
    # every try of the robust cascade gets the caller's PlanarizeOptions with projection / iterations
    # replaced (dataclasses.replace), in the documented order; a setting passed as a keyword is refused
    import dataclasses

    from nodes.planarize import Planarize, core

    assert list(Planarize.params) == [f.name for f in dataclasses.fields(PlanarizeOptions)]
    V, fv, fo, kw = _case()
    seen = []
    orig = core.planarize_once

    def spy(*a, opts, **k):
        seen.append((opts, k["support_plane"], k["line_search"], k["fallback"]))
        return orig(*a, opts=opts, **k)

    monkeypatch.setattr(core, "planarize_once", spy)
    monkeypatch.setattr(core, "_acceptance_score", lambda info, tol: 2.0)   # no try is accepted: all run
    opts = PlanarizeOptions(iterations=3, polish_iterations=5, nearest_iterations=2, tol=1e-5, aux_metric=0.02)
    out = planarize(V, fv, fo, opts=opts, **kw)
    got = [(o.projection, o.iterations, plane, ls) for o, plane, ls, _ in seen]
    assert got == [("nearest", 3, False, False), ("gp", 10, False, False), ("nearest", 3, True, False),
                   ("gp", 10, True, False), ("nearest", 3, True, True), ("nearest", 3, False, True)]
    assert all(dataclasses.replace(o, projection="nearest", iterations=3) == opts for o, *_ in seen)
    assert not any(fb for *_, fb in seen)                  # the cascade replaces the fallback
    assert len(out["info"]["attempts"]) == 6 and out["info"]["attempt_used"] in range(1, 7)
    with pytest.raises(TypeError, match="opts=PlanarizeOptions"):
        planarize(V, fv, fo, projection="gp", **kw)
