"""The seeded random boundaries of nodes/oracle/random_boundaries.py (issue 17) and the independent checks
of bench/robustness.py: determinism, simple counter-clockwise polygons, coverage of the drawn features,
self-equilibrated loads, supports, validation of the graphs built from the example templates."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from nodes.boundary import make_boundary
from nodes.oracle import random_boundaries as rb

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
import robustness  # noqa: E402

SEED = 17
N = 60


@pytest.fixture(scope="module")
def shells():
    return rb.shell_cases(N, SEED)


@pytest.fixture(scope="module")
def trusses():
    return rb.truss_cases(N, SEED)


def test_deterministic_and_prefix_stable(shells, trusses):
    assert json.dumps(rb.shell_cases(N, SEED)) == json.dumps(shells)
    assert json.dumps(rb.truss_cases(N, SEED)) == json.dumps(trusses)
    # the first k cases do not depend on how many are asked for
    assert json.dumps(rb.shell_cases(5, SEED)) == json.dumps(shells[:5])
    assert json.dumps(rb.truss_case(SEED, 7)) == json.dumps(trusses[7])
    # another seed gives other polygons
    other = rb.shell_cases(5, SEED + 1)
    assert all(a["boundary"]["polygon"] != b["boundary"]["polygon"] for a, b in zip(other, shells[:5]))
    assert len({c["name"] for c in shells + trusses}) == 2 * N


def _check_polygon(c, n_range):
    P = np.asarray(c["boundary"]["polygon"], float)
    f = c["features"]
    assert n_range[0] <= len(P) <= n_range[1] and f["n_vertices"] == len(P)
    poly = shapely.Polygon(P)
    assert poly.is_valid and poly.exterior.is_simple, c["name"]
    assert rb.signed_area(P) > 0 and shapely.Polygon(P).exterior.is_ccw  # BoundaryInput's orientation
    ang = rb.corner_angles_deg(P)
    # interior angles of a simple polygon sum to (n - 2) 180 deg
    assert abs(ang.sum() - (len(P) - 2) * 180.0) < 1e-8
    assert rb.MIN_ANGLE_DEG <= ang.min() and ang.max() <= 360 - rb.MIN_ANGLE_DEG
    assert f["convex"] == bool(ang.max() < 180.0) == bool(abs(poly.convex_hull.area - poly.area) < 1e-9 * poly.area)
    span = rb.polygon_span(P)
    assert rb.SPAN_RANGE_M[0] - 1e-9 <= span <= rb.SPAN_RANGE_M[1] + 1e-9
    assert span == pytest.approx(f["span_m"], rel=1e-12)
    for a in f["straight_corner_deg"]:  # each drawn straight corner is in the polygon (neighbours moved a little)
        assert rb.STRAIGHT_RANGE_DEG[0] <= a <= rb.STRAIGHT_RANGE_DEG[1]
        assert np.min(np.abs(ang - a)) < 1e-6
    elen = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    if f["short_edge_m"] is not None:
        assert np.min(np.abs(elen - f["short_edge_m"])) < 1e-9 * span
        assert f["short_edge_m"] <= 0.03 * span + 1e-9
    # BoundaryInput accepts it as given (no reorientation, no self-intersection)
    b = make_boundary(P.tolist(), **{k: v for k, v in c["boundary"].items() if k in ("z", "support", "forces")})
    assert not b["reoriented"]
    return ang, span, f


def test_polygons_valid_and_features_covered(shells, trusses):
    for cases, n_range in ((shells, (4, 9)), (trusses, (4, 16))):
        angs, spans, feats = zip(*(_check_polygon(c, n_range) for c in cases))
        allang = np.concatenate(angs)
        # coverage: convex and non-convex, nearly straight corners, short edges, the span range
        assert 0.3 * N <= sum(f["convex"] for f in feats) <= 0.7 * N
        straight = allang[(allang >= 170) & (allang <= 179)]
        assert len(straight) >= 0.3 * N and straight.min() < 172 and straight.max() > 177
        assert sum(f["short_edge_m"] is not None for f in feats) >= 0.15 * N
        assert min(spans) < 15 and max(spans) > 55
        counts = {f["n_vertices"] for f in feats}
        assert counts >= set(range(n_range[0], min(n_range[1], 9) + 1))
    assert max(len(c["boundary"]["polygon"]) for c in trusses) >= 15


def test_shell_supports_and_heights(shells):
    kinds, heights = set(), set()
    for c in shells:
        b = c["boundary"]
        n = len(b["polygon"])
        assert len(b["support"]) == n and len(b["z"]) == n and b["target_vertices"] == 1100
        assert set(b["support"]) <= set(rb.SUPPORT_CHOICES)
        assert any(s in ("fixed", "free_z") for s in b["support"]), c["name"]
        kinds |= set(b["support"])
        heights.add(c["features"]["heights"])
        z = np.asarray(b["z"])
        if c["features"]["heights"] == "flat":
            assert np.all(z == 0)
        else:
            assert np.ptp(z) > 0
    assert kinds == {"fixed", "free_z", "none"} and heights == {"flat", "sloped", "sloped_noisy"}
    mixed = [c for c in shells if len(set(c["boundary"]["support"])) == 3]
    assert len(mixed) >= 5


def test_loads_self_equilibrated(trusses):
    loaded_straight = 0
    for c in trusses:
        P = np.asarray(c["boundary"]["polygon"])
        F = np.asarray(c["boundary"]["forces"])
        assert F.shape == (len(P), 2)
        mag = np.linalg.norm(F, axis=1)
        assert np.sum(mag > 0) >= 2 and 1e4 * (1 - 1e-12) <= mag.max() <= 1e5 * (1 + 1e-12)
        e_force, e_moment = rb.equilibrium_error(P, F)
        assert e_force <= 1e-12 and e_moment <= 1e-12, c["name"]
        # zero net force and moment about the centroid means zero moment about any point, e.g. (0, 0)
        m0 = float(np.sum(P[:, 0] * F[:, 1] - P[:, 1] * F[:, 0]))
        assert abs(m0) <= 1e-12 * mag.sum() * (rb.polygon_span(P) + np.abs(P).max())
        ang = rb.corner_angles_deg(P)
        loaded_straight += bool(np.any((ang[mag > 0] >= 170) & (ang[mag > 0] <= 179)))
    assert loaded_straight >= 5  # loads on nearly straight corners (the lost 175 deg corner)


def test_equilibrium_projection():
    """The projection is the least-squares one: idempotent, leaves equilibrated loads alone, keeps unloaded
    vertices unloaded, and its correction is orthogonal to the equilibrated subspace."""
    rng = np.random.default_rng(0)
    P = rng.uniform(0, 20, (7, 2))
    F = rng.normal(size=(7, 2))
    F[3] = 0.0
    G = rb.self_equilibrated_loads(P, F)
    assert np.all(G[3] == 0) and max(rb.equilibrium_error(P, G)) < 1e-14
    np.testing.assert_allclose(rb.self_equilibrated_loads(P, G), G, atol=1e-14)
    H = rb.self_equilibrated_loads(P, rng.normal(size=(7, 2)) * (np.arange(7) != 3)[:, None])
    assert abs(np.sum((F - G) * H)) < 1e-12  # F - G is orthogonal to every equilibrated load on the same vertices
    # a pair of equal and opposite forces along the line joining their points is equilibrated
    Q = np.array([[0.0, 0.0], [4.0, 3.0], [0.0, 5.0]])
    pair = np.array([[-4.0, -3.0], [4.0, 3.0], [0.0, 0.0]])
    np.testing.assert_allclose(rb.self_equilibrated_loads(Q, pair), pair, atol=1e-13)
    assert rb.equilibrium_error(Q, np.array([[1.0, 0], [-1.0, 0], [0, 0]]))[1] > 0.1  # a couple is not


def test_graphs_validate_with_cli(shells, trusses, tmp_path):
    from nodegraph.cli import main

    demo = json.loads((ROOT / "graphs" / "demo.json").read_text())
    t2d = json.loads((ROOT / "graphs" / "truss2d_square_shear.json").read_text())
    paths = []
    for c in shells[:15]:
        g = rb.shell_graph(demo, c)
        assert g["nodes"]["boundary"]["params"] == c["boundary"] and g["nodes"]["opt"] == demo["nodes"]["opt"]
        paths.append(tmp_path / f"{c['name']}.json")
        paths[-1].write_text(json.dumps(g))
    for c in trusses[:15]:
        g = rb.truss_graph(t2d, c)
        P = np.asarray(c["boundary"]["polygon"])
        assert g["nodes"]["quads"]["params"]["edge_length"] == pytest.approx(np.ptp(P, axis=0).max() / 20)
        paths.append(tmp_path / f"{c['name']}.json")
        paths[-1].write_text(json.dumps(g))
    for p in paths:
        assert main(["validate", str(p)]) == 0, p
    bad = json.loads(paths[0].read_text())
    bad["nodes"]["boundary"]["params"]["target_vertices"] = "many"  # the check can fail
    paths[0].write_text(json.dumps(bad))
    assert main(["validate", str(paths[0])]) == 2


# ------------------------------------------------------------------ the bench's independent checks
def test_support_height_error():
    P = [[0, 0], [10, 0], [10, 10], [0, 10]]
    z = [0.0, 1.0, 1.0, 0.0]
    support = ["fixed", "none", "free_z", "fixed"]
    # vertices: on edge 0 at x = 2.5 (given z 0.25), on edge 3 at y = 4 (given 0), corner 0, on the free
    # edge 1, on the free_z edge 2 and an interior one: only the first three count
    V = np.array([[2.5, 0, 0.25 + 0.01], [0, 4, -0.03], [0, 0, 0.002], [10, 5, 9.0], [5, 10, 7.0], [5, 5, 3.0]])
    assert robustness.support_height_error(V, P, z, support) == pytest.approx(0.03, abs=1e-15)
    assert robustness.support_height_error(V, P, z, "none") is None
    # corner 1 is shared by the fixed edge 0 and the free edge 1: it counts, at its given height 1
    V2 = np.r_[V, [[10, 0, 1.2]]]
    assert robustness.support_height_error(V2, P, z, support) == pytest.approx(0.2, abs=1e-12)


def test_max_outside():
    L = [[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]]  # L-shape, re-entrant corner (1, 1)
    X = np.array([[2, 1], [1, 2], [0, 0], [2, 0], [0.5, 0.5]], float)
    # the chord (2,1)-(1,2) is outside the L except its ends; a point (2 - t, 1 + t) is min(t, 1 - t) from it
    # (from the lines y = 1 and x = 1), so the farthest is the midpoint (1.5, 1.5) at 0.5 m
    assert robustness.max_outside(L, X, [[0, 1]]) == pytest.approx(0.5, rel=1e-12)
    assert robustness.max_outside(L, X, [[2, 3], [3, 0], [2, 4]]) == 0.0  # along an edge, inside
    X2 = np.array([[0.5, 1.5], [1.5, 0.5]])  # through the re-entrant corner exactly: touches, stays in
    assert robustness.max_outside(L, X2, [[0, 1]]) < 1e-12


def test_truss_equilibrium():
    """A triangle truss: apex (0, 1) loaded by (0, -2) N, the base corners (+-1, 0) by (0, 1) N each; struts
    to the apex carry -sqrt(2) N (compression), the base tie +1 N (tension)."""
    P = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    F = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, -2.0]])  # self-equilibrated
    E = np.array([[0, 2], [1, 2], [0, 1]])
    f = np.array([-math.sqrt(2), -math.sqrt(2), 1.0])
    eq, moved = robustness.truss_equilibrium(P, F, P, E, f)
    assert eq < 1e-15 and moved == 0.0
    eq, _ = robustness.truss_equilibrium(P, F, P, E, f * 1.01)  # wrong forces are seen
    assert eq == pytest.approx(0.01, rel=1e-9)  # apex: 0.01 x 2 N of a largest load of 2 N
    eq, moved = robustness.truss_equilibrium(P, F, P + [0.0, 0.01], E, f)  # nodes off the loaded vertices
    assert moved == pytest.approx(0.01)
