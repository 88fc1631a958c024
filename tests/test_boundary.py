"""BoundaryInput: checks, reorientation, and the quality of the triangulation."""
import numpy as np
import pytest

from nodegraph.errors import NodeError
from nodegraph.testing import run_node
from nodes.boundary import BoundaryError, BoundaryInput, make_boundary, signed_area, triangulate_domain
from nodes.records import SUPPORT_FIXED, SUPPORT_FREE_Z, SUPPORT_NONE

RECT = [[0, 0], [10, 0], [10, 8], [0, 8]]


def run(**params):
    return run_node(BoundaryInput, params=params)


@pytest.mark.parametrize(
    "params, field, words",
    [
        (dict(polygon=[[0, 0], [1, 0]]), "polygon", "at least 3"),
        (dict(polygon=[[0, 0], [1, 1], [1, 0], [0, 1]]), "polygon", "self-intersecting"),
        (dict(polygon=[[0, 0], [1, 0], [1, 0], [0, 1]]), "polygon", "coincide"),
        (dict(polygon=RECT, z=[0, 1]), "z", "2 entries but the polygon has 4 vertices"),
        (dict(polygon=RECT, support=["fixed", "none"]), "support", "2 entries but the polygon has 4 edges"),
        (dict(polygon=RECT, forces=[[1, 0]] * 3), "forces", "expected shape (4, 2)"),
        (dict(polygon=RECT, forces=[[1, 0], [0, 0], [0, 0], [0, 0]]), "forces", "net force (1, 0) N"),
    ],
)
def test_errors_name_the_parameter(params, field, words):
    with pytest.raises(NodeError) as ei:
        run(**params)
    assert ei.value.param == field
    assert words in str(ei.value)


def test_unbalanced_moment_is_reported():
    # a couple: zero net force, nonzero moment 1 N * 10 m
    forces = [[0, -1], [0, 1], [0, 0], [0, 0]]
    with pytest.raises(BoundaryError) as ei:
        make_boundary(RECT, forces=forces)
    assert "net force (0, 0) N" in str(ei.value)
    assert "net moment 10 N*m" in str(ei.value)


def test_balanced_loads_accepted():
    # pure shear on a square: tension along one diagonal, compression along the other
    b = make_boundary([[0, 0], [1, 0], [1, 1], [0, 1]], forces=[[-1, -1], [-1, 1], [1, 1], [1, -1]])
    assert b["has_forces"] and np.allclose(b["forces"].sum(0), 0)


def test_unknown_support_kind_suggests():
    with pytest.raises(BoundaryError) as ei:
        make_boundary(RECT, support="fixd")
    assert ei.value.field == "support"


def test_clockwise_is_reoriented_with_its_data():
    cw = RECT[::-1]  # (0,8), (10,8), (10,0), (0,0): clockwise
    z = [1.0, 2.0, 3.0, 4.0]
    support = ["fixed", "none", "free_z", "none"]  # edge (0,8)-(10,8) is fixed, (10,0)-(0,0) is free_z
    b = make_boundary(cw, z=z, support=support)
    assert b["reoriented"]
    P = b["polygon"]
    assert signed_area(P) > 0
    assert np.allclose(P[0], cw[0])  # vertex 0 stays vertex 0
    # heights travel with their vertices
    for p, zz in zip(cw, z):
        k = int(np.flatnonzero(np.all(np.isclose(P, p), axis=1))[0])
        assert b["z"][k] == zz
    # supports travel with their (undirected) edges
    n = len(P)
    for i, s in enumerate(support):
        e = {tuple(cw[i]), tuple(cw[(i + 1) % n])}
        k = [j for j in range(n) if {tuple(P[j]), tuple(P[(j + 1) % n])} == e][0]
        assert b["support"][k] == ["none", "free_z", "fixed"].index(s)


def test_triangulation_quality_and_markers():
    out, m = run(polygon=[[0, 0], [10, 0], [12, 5], [6, 9], [1, 6]], z=[0, 1, 2, 1, 0],
                 support=["fixed", "free_z", "none", "fixed", "none"], edge_length=0.5)
    mesh, b = out["mesh"], out["boundary"]
    V, F = mesh["V"], mesh["F"]
    # Euler characteristic of a disk
    E = {tuple(sorted(e)) for e in np.r_[F[:, :2], F[:, 1:], F[:, [2, 0]]].tolist()}
    assert len(V) - len(E) + len(F) == 1
    # counter-clockwise faces, quality bound
    a, bb, c = V[F[:, 0], :2], V[F[:, 1], :2], V[F[:, 2], :2]
    cross = (bb[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (bb[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    assert np.all(cross > 0)
    assert m["min_angle_deg"] >= 29.9
    assert abs(m["median_edge_length_m"] / 0.5 - 1) < 0.15
    assert np.isclose(0.5 * cross.sum(), m["area_m2"])
    # boundary vertices lie on their polygon edge, with the edge's support code and linear heights
    P, n = b["polygon"], len(b["polygon"])
    bl = mesh["boundary_loop"]
    e = mesh["vertex_edge"][bl]
    A, B = P[e], P[(e + 1) % n]
    t = np.einsum("ij,ij->i", V[bl, :2] - A, B - A) / np.einsum("ij,ij->i", B - A, B - A)
    assert np.allclose(A + t[:, None] * (B - A), V[bl, :2], atol=1e-9)
    assert np.allclose(V[bl, 2], (1 - t) * b["z"][e] + t * b["z"][(e + 1) % n])
    corner = mesh["vertex_corner"] >= 0
    assert corner.sum() == n
    edge_pts = mesh["boundary_vertex"] & ~corner
    assert np.array_equal(mesh["vertex_support"][edge_pts], b["support"][mesh["vertex_edge"][edge_pts]])
    # corner 1 joins edge 0 (fixed) and edge 1 (free_z): the stronger, fixed
    c1 = int(np.flatnonzero(mesh["vertex_corner"] == 1)[0])
    assert mesh["vertex_support"][c1] == SUPPORT_FIXED
    c3 = int(np.flatnonzero(mesh["vertex_corner"] == 3)[0])  # edges 2 (none) and 3 (fixed)
    assert mesh["vertex_support"][c3] == SUPPORT_FIXED
    c0 = int(np.flatnonzero(mesh["vertex_corner"] == 0)[0])  # edges 4 (none) and 0 (fixed)
    assert mesh["vertex_support"][c0] == SUPPORT_FIXED
    c2 = int(np.flatnonzero(mesh["vertex_corner"] == 2)[0])  # edges 1 (free_z) and 2 (none)
    assert mesh["vertex_support"][c2] == SUPPORT_FREE_Z
    assert np.all(mesh["vertex_support"][~mesh["boundary_vertex"]] == -1)
    assert SUPPORT_NONE in set(mesh["vertex_support"].tolist())
    # harmonic extension: maximum principle
    inner = ~mesh["boundary_vertex"]
    assert V[inner, 2].min() >= b["z"].min() - 1e-9 and V[inner, 2].max() <= b["z"].max() + 1e-9


def test_target_vertex_count():
    out, m = run(polygon=RECT, target_vertices=1600)
    assert 0.8 * 1600 < m["vertices"] < 1.25 * 1600


def test_harmonic_extension_reproduces_linear_heights():
    b = make_boundary(RECT, z=[0.0, 1.0, 1.8, 0.8])  # z = 0.1 x + 0.1 y on the corners
    mesh = triangulate_domain(b, edge_length=1.0)
    V = mesh["V"]
    assert np.allclose(V[:, 2], 0.1 * V[:, 0] + 0.1 * V[:, 1], atol=1e-9)


@pytest.mark.parametrize("size", [1e-3, 1.0, 1e3])
def test_triangulation_is_scale_invariant(size):
    # Triangle reads its area bound without exponents: a small bound once became stray flags and crashed
    b = make_boundary([[0, 0], [size, 0], [size, size], [0, size]])
    mesh = triangulate_domain(b, target_vertices=9000)
    assert 0.8 * 9000 < len(mesh["V"]) < 1.25 * 9000
    assert np.allclose(mesh["V"][mesh["boundary_loop"], :2].max(axis=0), [size, size])


def test_corner_diagonals_inside_only():
    """Segments between polygon vertices that lie inside: the two diagonals of a square; on an L-shaped
    domain the ones through the notch are left out, and collinear boundary vertices give no segment
    along the boundary."""
    from nodes.boundary import corner_diagonals

    assert sorted(map(tuple, corner_diagonals(np.array(RECT, float)).tolist())) == [(0, 2), (1, 3)]
    L = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    got = {tuple(p) for p in corner_diagonals(L).tolist()}
    assert (2, 4) not in got and (1, 4) not in got  # both leave the L through the notch
    assert {(0, 2), (0, 3), (0, 4), (3, 5), (1, 3)} == got
    beam = np.array([[0, 0], [2, 0], [4, 0], [4, 1], [0, 1]], float)
    assert (0, 2) not in {tuple(p) for p in corner_diagonals(beam).tolist()}  # along the bottom edge


@pytest.mark.parametrize("clockwise", [False, True])
def test_creases_are_chains_of_mesh_edges(clockwise):
    """Every crease becomes a chain of mesh edges from one polygon vertex to the other (points on the
    segment, consecutive ones joined by an edge); indices refer to the polygon as given."""
    P = [[0, 0], [10, 0], [10, 8], [0, 8]]
    if clockwise:
        P = P[::-1]  # given vertex k is (0,0), (0,8), (10,8), (10,0): the pair (0, 2) is still a diagonal
    out, m = run(polygon=P, edge_length=0.7, creases=[[0, 2]])
    V, F = out["mesh"]["V"][:, :2], out["mesh"]["F"]
    a, b = np.array(P[0], float), np.array(P[2], float)
    d = (b - a) / np.linalg.norm(b - a)
    dist = np.abs((V - a) @ np.array([-d[1], d[0]]))
    on = np.flatnonzero(dist < 1e-9 * 10)
    t = (V[on] - a) @ d
    chain = on[np.argsort(t)]
    assert np.isclose(t.min(), 0) and np.isclose(t.max(), np.linalg.norm(b - a)) and len(chain) > 10
    E = {tuple(sorted(e)) for e in np.r_[F[:, :2], F[:, 1:], F[:, [2, 0]]].tolist()}
    assert all(tuple(sorted((int(p), int(q)))) in E for p, q in zip(chain[:-1], chain[1:]))
    # Triangle's bound is not guaranteed next to constrained segments that Y keeps unsplit (the boundary)
    assert m["min_angle_deg"] >= 20.0


def test_crease_errors_name_the_parameter():
    with pytest.raises(NodeError) as e:
        run(polygon=[[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], creases=[[2, 4]])
    assert e.value.param == "creases" and "leaves the domain" in str(e.value)
    with pytest.raises(NodeError) as e:  # along the bottom edge, through the collinear vertex 1
        run(polygon=[[0, 0], [2, 0], [4, 0], [4, 1], [0, 1]], creases=[[0, 2]])
    assert e.value.param == "creases" and "along its boundary" in str(e.value)
    with pytest.raises(NodeError) as e:
        run(polygon=RECT, creases=[[0, 7]])
    assert e.value.param == "creases"
    with pytest.raises(NodeError) as e:
        run(polygon=RECT, creases="diagonals")
    assert e.value.param == "creases"


# the square with shear couples at points offset along its edges, a regular 16-gon: corner diagonals that
# cross at tiny angles and meet in near-coincident points (Triangle failed with "triexit(1)" or a
# segmentation fault; the 16-gon gave 17,696 vertices with a 0.49 deg minimum angle at 3000 requested)
OFFSET_SQUARE = ([[0, 0], [1, 0], [2, 0], [3, 0], [3, 1], [3, 2], [3, 3], [2, 3], [1, 3], [0, 3], [0, 2], [0, 1]],
                 [[0, 0], [-1, 0], [1, 0], [0, 0], [0, -1], [0, 1], [0, 0], [1, 0], [-1, 0], [0, 0], [0, -1], [0, 1]])
_th = np.arange(16) * np.pi / 8
GON16 = ((10 * np.c_[np.cos(_th), np.sin(_th)]).tolist(),
         (np.c_[np.cos(_th), np.sin(_th)] * (np.arange(16) % 2 == 0)[:, None]).tolist())


@pytest.mark.parametrize("case", [OFFSET_SQUARE, GON16], ids=["offset_square", "16gon"])
def test_corner_diagonals_mesh_is_bounded_and_of_quality(case):
    from nodes.boundary import check_pslg

    out, m = run(polygon=case[0], forces=case[1], target_vertices=3000, creases="corner_diagonals")
    mesh = out["mesh"]
    assert m["vertices"] <= 1.2 * 3000 and m["min_angle_deg"] >= 12.0
    assert m["n_creases"] >= 8 and m["n_creases_dropped"] > 0
    # the creases kept are chains of mesh edges: every crease point is a mesh vertex (spot check: the
    # polygon vertices are, and the mesh is a valid planar graph)
    V, F = mesh["V"][:, :2], mesh["F"]
    E = np.unique(np.sort(np.r_[F[:, :2], F[:, 1:], F[:, [2, 0]]], axis=1), axis=0)
    assert check_pslg(V, E, 10.0) is None
    # to rounding: the mesh is built relative to the bounding-box corner and shifted back (1.6e-12 seen)
    area = abs(signed_area(np.asarray(case[0], float)))
    assert np.sum(np.abs(signed_area_tri(V, F))) == pytest.approx(area, rel=1e-11)


def signed_area_tri(V, F):
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))


def test_pslg_check_finds_what_triangle_must_not_get():
    from nodes.boundary import check_pslg

    X = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]])
    sq = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    assert check_pslg(X, sq, 1.0) is None
    assert "cross" in check_pslg(X, np.r_[sq, [[0, 2], [1, 3]]], 1.0)          # the two diagonals
    assert "cross" in check_pslg(X, np.r_[sq, [[0, 2], [0, 4]]], 1.0)          # overlap along a diagonal
    assert check_pslg(X, np.r_[sq, [[0, 4], [4, 2]]], 1.0) is None             # split at 4: fine
    assert "duplicate" in check_pslg(np.r_[X, [[0.5, 0.5 + 1e-12]]], sq, 1.0)
    assert "zero length" in check_pslg(X, np.r_[sq, [[4, 4]]], 1.0)


def test_a_crash_of_triangle_is_an_error_not_the_end_of_the_process(monkeypatch):
    # Triangle runs in a forked child: a segmentation fault there must come back as an error naming the
    # node's parameter (simulated: the child kills itself with SIGSEGV)
    import os
    import signal

    import igl.triangle

    monkeypatch.setattr(igl.triangle, "triangulate", lambda *a, **k: os.kill(os.getpid(), signal.SIGSEGV))
    with pytest.raises(NodeError) as e:
        run(polygon=RECT, target_vertices=100)
    assert "Triangle crashed" in str(e.value) and e.value.param == "polygon"


def test_user_creases_too_close_are_an_error():
    # the diagonals of a long thin quadrilateral leave their corners at 5.7 and 7.4 deg to the long edges
    # and cross at 13 deg: no quality mesh holds them
    P = [[0, 0], [10, 0], [10, 1], [0, 1.3]]
    with pytest.raises(NodeError) as e:
        run(polygon=P, target_vertices=500, creases=[[0, 2], [1, 3]])
    assert e.value.param == "creases" and "less than 15 deg" in str(e.value)
    _, m = run(polygon=P, target_vertices=500, creases="corner_diagonals")  # drops them, meshes the rest
    assert m["n_creases"] == 0 and m["n_creases_dropped"] == 2 and m["min_angle_deg"] >= 20.0
