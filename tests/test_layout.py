"""Layout optimization oracle: known optima, equilibrium of the result, the fixed-topology LP."""
import numpy as np
import pytest

from nodes.oracle.layout import (
    equilibrium_matrix,
    layout_optimize,
    min_volume_fixed_topology,
)


@pytest.mark.parametrize("method", ["full", "adding"])
def test_two_opposite_forces_one_bar(method):
    """|F| d: forces ±F at two vertices of a convex polygon, distance d (both LP strategies)."""
    P = np.array([[-1, 0], [0, -0.5], [1, 0], [0, 0.5]])
    F = 3.0
    f = np.array([[-F, 0], [0, 0], [F, 0], [0, 0]])
    r = layout_optimize(P, f, 0.2, method=method)
    assert r["converged"] and r["method"] == method and abs(r["volume"] - F * 2.0) < 1e-6
    # the members used carry tension and form the straight bar (all on the x axis)
    X = r["nodes"]
    assert np.all(r["forces"] > 0) and np.allclose(X[r["members"]][..., 1], 0)


def test_rectangle_corner_loads_two_ties():
    P = np.array([[0, 0], [2, 0], [2, 1], [0, 1]])
    f = np.array([[-1, 0], [1, 0], [1, 0], [-1, 0]])
    r = layout_optimize(P, f, 0.25)
    assert abs(r["volume"] - 4.0) < 1e-6


def test_nonconvex_domain_goes_around_the_corner():
    """L-shape, forces pulling two tips apart whose straight segment leaves the domain: the optimum
    is longer than |F| d and its members lie inside the polygon."""
    import shapely

    P = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]])
    f = np.zeros((6, 2))
    d = (P[2] - P[4]) / np.linalg.norm(P[2] - P[4])
    # a pair along the line through vertices 2 and 4 (which crosses the notch) plus equilibrium
    f[2], f[4] = d, -d
    r = layout_optimize(P, f, 0.25, method="adding")
    assert r["converged"]
    assert abs(r["volume"] - layout_optimize(P, f, 0.25, method="full")["volume"]) < 1e-6 * r["volume"]
    assert r["volume"] > np.linalg.norm(P[2] - P[4]) * 1.05
    poly = shapely.Polygon(P).buffer(1e-9)
    segs = shapely.linestrings(r["nodes"][r["members"]])
    assert shapely.covers(poly, segs).all()
    # equilibrium of the returned truss
    full = np.zeros((len(r["nodes"]), 2))
    full[:6] = f
    B, ell = equilibrium_matrix(r["nodes"], r["members"])
    assert np.abs(B @ r["forces"] + full.ravel()).max() < 1e-7
    assert abs(np.sum(np.abs(r["forces"]) * ell) - r["volume"]) < 1e-7


def test_fixed_topology_lp():
    """A triangle truss: unique forces by statics; Σ|q|ℓ by hand. Loads (0,-2) at the apex, +1 up at
    each base node: legs compress by sqrt(2), the base ties with 1."""
    V = np.array([[0.0, 0], [2, 0], [1, 1]])
    E = np.array([[0, 1], [1, 2], [0, 2]])
    loads = np.array([[0.0, 1], [0, 1], [0, -2]])
    q, vol = min_volume_fixed_topology(V, E, loads)
    assert np.allclose(q, [1.0, -np.sqrt(2), -np.sqrt(2)])
    assert np.isclose(vol, 2 * 1.0 + 2 * np.sqrt(2) * np.sqrt(2))
    with pytest.raises(ValueError, match="infeasible|failed"):
        min_volume_fixed_topology(V, E[:1], loads)
