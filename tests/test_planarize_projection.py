"""Planarize's least-distance projection (issue 6, "does not change the mesh much"): the Gauss-Newton
projection to the INPUT in a weighted metric, checked against closed forms and an independent KKT solve."""
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spl

from nodes.planarize import planarize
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
    gp = planarize(V, fv, fo, projection="gp", **kw)
    for out in (near, gp):
        _check(out, fv, fo)
    mv_near = np.linalg.norm(near["V"] - V, axis=1)
    mv_gp = np.linalg.norm(gp["V"] - V, axis=1)
    assert mv_near.mean() <= mv_gp.mean()
    assert near["info"]["projection"] == "nearest" and near["info"]["nearest_iterations"] >= 1
    # a heavier support metric keeps the supported vertices closer to their input (they glide less)
    sup = near["supported"]
    stiff = planarize(V, fv, fo, support_metric=100.0, **kw)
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
    out = planarize(V, fv, fo, iterations=0, nearest_iterations=20, **kw)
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
