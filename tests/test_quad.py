"""QuadExtract: MIQ parametrization, isoline extraction, PolyMesh attributes and quality (nodes/quad)."""
from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LinearRing

from nodegraph.testing import run_node
from nodes.quad import metrics as M
from nodes.quad.crossfield import CrossFieldOptions, cross_field
from nodes.quad.miq import cut_and_seams, seamless_parametrization
from nodes.quad.node import CrossField, QuadExtract
from nodes.quad.quadmesh import QuadExtractOptions, quad_extract
from nodes.quad.synthetic import L_SHAPE, _height, make_case

ELL = 0.25


def _cf(rec, **kw):
    return cross_field(rec["V"], rec["F"], rec["dir1"], rec["sigma1"], rec["sigma2"], rec["boundary_vertex"],
                       CrossFieldOptions(**kw))


CASES = {
    "star_flat": dict(field="star", height="flat"),
    "lemon_saddle": dict(field="lemon", height="saddle"),
    "quarters_L": dict(field="designed", height="flat", polygon=L_SHAPE,
                       designed=([(-1.0, -1.0), (-1.0, 1.0)], [1, -1])),
    "curvature_dome": dict(field="curvature", height="dome"),
}


@pytest.fixture(scope="module")
def results():
    out = {}
    for name, kw in CASES.items():
        # 20 quads across the 4 m domain, 2000 triangle vertices
        rec, b, _ = make_case(target_vertices=2000, **kw)
        cf = _cf(rec)
        mesh, m = quad_extract(cf, b, QuadExtractOptions(edge_length=0.2))
        out[name] = (rec, b, cf, mesh, m)
    return out


def assert_quality_targets(m: dict) -> None:
    """QuadExtract's quality goals on its metrics: quads, no flips, regular away from singularities, right
    angles, aligned with the field, edge length on target."""
    assert m["interior_quad_fraction"] >= 0.98
    assert m["n_flipped"] == 0 and m["n_degenerate"] == 0
    assert m["n_irregular_away_from_singularities"] == 0
    assert m["mean_corner_deviation_deg"] < 4.0
    assert m["mean_misalignment_deg"] < 2.0
    assert abs(m["median_edge_length_over_target"] - 1) < 0.10


@pytest.mark.parametrize("name", list(CASES))
def test_quality_targets(results, name):
    mesh, m = results[name][3:]
    assert_quality_targets(m)
    # faces counter-clockwise seen from +z
    assert np.all(M.signed_areas_xy(mesh["V"], mesh["face_vertices"], mesh["face_offsets"]) > 0)


def test_valence_at_singularities(results):
    for name in ("lemon_saddle", "quarters_L"):
        _, _, cf, mesh, _ = results[name]
        val, k = mesh["valence"][mesh["singular"]], mesh["singular_index"][mesh["singular"]]
        assert len(k) == len(cf["singular_index"])
        assert np.all(val == 4 - k)  # +1/4 -> valence 3, -1/4 -> valence 5
        irregular = (~mesh["boundary_vertex"]) & (mesh["valence"] != 4)
        assert np.array_equal(irregular, mesh["singular"])  # valence 4 everywhere else


def test_seams_are_integer_rotations_and_singularities_integer():
    rec, _, _ = make_case("designed", "saddle", target_vertices=1200, designed=([(-1.0, -0.8), (0.9, 1.0)], [1, -1]))
    cf = _cf(rec)
    cut = cut_and_seams(cf["V"], cf["F"], cf["d1"], cf["d2"])
    par = seamless_parametrization(cf["V"], cf["F"], cf["d1"], cf["d2"], ELL, cf["singular_vertices"], cut=cut)
    uv, Fc, I = par["uv"], par["Fc"], par["I"]
    f, k, g, j, r = cut["seam"]
    assert len(f) > 0 and np.any(r != 0)
    c, s = np.rint(np.cos(r * np.pi / 2)), np.rint(np.sin(r * np.pi / 2))
    Rt = np.stack([np.c_[c, s], np.c_[-s, c]], axis=1)  # rows of M(r)
    ts = []
    for p, q in ((Fc[f, k], Fc[g, (j + 1) % 3]), (Fc[f, (k + 1) % 3], Fc[g, j])):
        assert np.array_equal(I[p], I[q])  # same original vertex on both sides
        ts.append(uv[q] - np.einsum("nij,nj->ni", Rt, uv[p]))
    assert np.abs(ts[0] - ts[1]).max() < 1e-7  # one translation per seam edge
    assert np.abs(ts[0] - np.rint(ts[0])).max() < 1e-7  # integer
    for v in cf["singular_vertices"]:
        assert np.abs(uv[I == v] - np.rint(uv[I == v])).max() < 1e-7
    assert par["flips"] == 0
    # the gradients follow h d1, h d2 on average (h = 1 / edge length)
    import igl
    G = igl.grad(par["Vc"], Fc)
    nf = len(Fc)
    gu = np.c_[G[:nf] @ uv[:, 0], G[nf:2 * nf] @ uv[:, 0], G[2 * nf:] @ uv[:, 0]]
    ratio = np.sum(gu * par["P1c"], 1) * ELL
    assert abs(np.median(ratio) - 1) < 0.1


def test_planarity_small_when_field_follows_curvature():
    pl = {}
    for rot in (0.0, 45.0):
        rec, b, _ = make_case("curvature", "dome", target_vertices=1500, rotate_deg=rot)
        _, m = quad_extract(_cf(rec), b, QuadExtractOptions(edge_length=ELL))
        assert m["interior_quad_fraction"] >= 0.98
        pl[rot] = m["planarity_mean"]
    assert pl[0.0] < 1e-3
    assert pl[45.0] > 5 * pl[0.0]


def test_boundary_attributes_and_lift():
    rec, b, _ = make_case("star", "saddle", target_vertices=1200, support=["fixed", "free_z", "none", "fixed"])
    mesh, _ = quad_extract(_cf(rec), b, QuadExtractOptions(edge_length=ELL))
    V = mesh["V"]
    P = b["polygon"]
    # every polygon corner is a vertex, flagged
    pc = mesh["polygon_corner"]
    assert sorted(pc[pc >= 0].tolist()) == list(range(len(P)))
    assert np.allclose(V[pc >= 0][np.argsort(pc[pc >= 0]), :2], P)
    ring = LinearRing(P)
    d = shapely.distance(shapely.points(V[:, :2]), ring)
    assert np.array_equal(mesh["boundary_vertex"], d < 1e-9)
    assert np.all(mesh["vertex_support"][~mesh["boundary_vertex"]] == -1)
    e = mesh["vertex_edge"]
    on_edge = mesh["boundary_vertex"] & (pc < 0)
    assert np.array_equal(mesh["vertex_support"][on_edge], b["support"][e[on_edge]])
    # corners take the stronger of their two edges
    sup = b["support"]
    exp = np.maximum(sup, np.roll(sup, 1))
    assert np.array_equal(mesh["vertex_support"][pc >= 0][np.argsort(pc[pc >= 0])], exp)
    # lifted onto z = s(x, y): interpolation error of the P1 mesh only
    s, _, _ = _height("saddle", V[:, :2])
    assert np.abs(V[:, 2] - s).max() < 2e-3


def test_metrics_on_known_quads():
    # unit square, then one vertex lifted by delta: diagonals at distance delta / 2
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    fv, fo = np.arange(4), np.array([0, 4])
    assert np.allclose(M.corner_angles(V, fv, fo), 90)
    assert M.planarity(V, fv, fo)[0] == pytest.approx(0, abs=1e-15)
    delta = 0.1
    V2 = V.copy()
    V2[2, 2] = delta
    el = np.mean([1, np.hypot(1, delta), np.hypot(1, delta), 1])
    # the lines (p0, p2) and (p1, p3) are at distance delta / 2 / sqrt(1 + delta^2 / 4) ... computed exactly:
    n = np.cross(V2[2] - V2[0], V2[3] - V2[1])
    dist = abs(np.dot(V2[1] - V2[0], n)) / np.linalg.norm(n)
    assert M.planarity(V2, fv, fo)[0] == pytest.approx(dist / el, rel=1e-12)
    assert dist == pytest.approx(delta / 2, rel=0.01)
    # misalignment of an axis grid against a field rotated by 10 degrees = 10 degrees
    fieldV = np.array([[-1, -1, 0], [2, -1, 0], [2, 2, 0], [-1, 2, 0.0]])
    fieldF = np.array([[0, 1, 2], [0, 2, 3]])
    a = np.radians(10)
    d1 = np.tile([np.cos(a), np.sin(a), 0], (2, 1))
    edges = np.array([[0, 1], [1, 2]])
    assert np.allclose(M.edge_misalignment(V, edges, fieldV, fieldF, d1), 10)
    assert not M.flipped_faces(V, fv, fo).any()
    assert M.flipped_faces(V, fv[::-1].copy(), fo).all()


def test_nodes_end_to_end():
    rec, b, _ = make_case("lemon", "flat", target_vertices=900)
    out, _ = run_node(CrossField, inputs={"field": rec})
    out2, m = run_node(QuadExtract, inputs={"cross": out["cross"], "boundary": b}, params={"edge_length": 0.3})
    mesh = out2["mesh"]
    fo, fv = mesh["face_offsets"], mesh["face_vertices"]
    assert fo.dtype == np.int64 and fv.dtype == np.int64 and fo[0] == 0 and fo[-1] == len(fv)
    assert mesh["vertex_support"].dtype == np.int8 and mesh["polygon_corner"].dtype == np.int64
    assert mesh["planarity"].shape == (len(fo) - 1,)
    assert np.all(mesh["planarity"][~mesh["is_quad"]] == 0)
    for key in ("interior_quad_fraction", "n_flipped", "mean_corner_deviation_deg", "mean_misalignment_deg",
                "median_edge_length_over_target", "planarity_max", "planarity_mean", "time_miq_s", "time_extract_s"):
        assert key in m
    from nodegraph.errors import NodeError
    with pytest.raises(NodeError):
        run_node(QuadExtract, inputs={"cross": out["cross"], "boundary": b}, params={"edge_length": 1e-5})


def test_boundary_aligned_design_is_all_quads():
    """Curvature-line field of a dome over a square, aligned with the boundary (CrossField align_boundary)
    plus integer boundary isolines: every face, boundary cells included, is a quad."""
    rec, b, _ = make_case("curvature", "dome", target_vertices=2000)
    cf = _cf(rec, align_boundary=True)
    _, m = quad_extract(cf, b, QuadExtractOptions(edge_length=0.2, align_boundary=True, boundary_align_deg=20.0))
    assert m["n_boundary_constraints"] > 0
    assert m["quad_fraction"] == 1.0 and m["n_flipped"] == 0
    assert m["mean_corner_deviation_deg"] < 4.0 and m["mean_misalignment_deg"] < 2.0
    free, _ = quad_extract(cf, b, QuadExtractOptions(edge_length=0.2))
    assert free["is_quad"].mean() < 0.99  # without the constraints the clipped boundary cells are polygons


def test_restore_polygon_corners_after_a_collapsed_cell():
    # a polygon with a nearly straight corner (175 deg) at (2, -0.0875) between (0,0) and (4,0); two
    # boundary faces whose common boundary edge was made to cut straight across it (what collapsing a
    # small boundary cell leaves): the corner is no mesh vertex, and for a re-entrant corner the edge
    # leaves the domain. restore_polygon_corners inserts it into that face, at its exact coordinates.
    from nodes.quad.extract import restore_polygon_corners

    for dy in (-0.0875, 0.0875):  # convex (outward bump) and re-entrant (inward) corner
        P = np.array([[0.0, 0.0], [2.0, dy], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0]])
        XY = np.array([[0.0, 0.0], [1.0, dy / 2], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0], [1.0, 1.0], [3.0, dy / 2]])
        # vertex 1 on edge 0, vertex 6 on edge 1; the face edge 1 -> 6 cuts across the corner P[1]
        fv = np.array([0, 1, 5, 4, 1, 6, 2, 3, 4, 5])
        fo = np.array([0, 4, 10])
        XY2, fv2, fo2, pc, n_ins = restore_polygon_corners(XY, fv, fo, P, 0.5)
        assert n_ins == 1 and len(XY2) == 8 and XY2[7].tolist() == P[1].tolist()
        assert pc[7] == 1 and pc[0] == 0 and pc[2] == 2 and pc[3] == 3 and pc[4] == 4 and np.sum(pc >= 0) == 5
        faces = [fv2[a:b] for a, b in zip(fo2[:-1], fo2[1:])]
        assert faces[0].tolist() == [0, 1, 5, 4] and faces[1].tolist() == [1, 7, 6, 2, 3, 4, 5]
        # the faces now tile the polygon exactly
        area = sum(shapely.Polygon(XY2[f]).area for f in faces)
        assert area == pytest.approx(shapely.Polygon(P).area, rel=1e-12)


@pytest.mark.parametrize("seed,field", [(0, "star"), (10, "lemon")])
def test_nearly_straight_loaded_corners_are_mesh_vertices(seed, field):
    # random polygons (tests/random_polygons.py) with nearly straight corners and short edges, scaled to
    # 4 m, a synthetic stress field: every polygon corner is a mesh vertex at its exact coordinates, named
    # in polygon_corner, and the faces tile the polygon (area) with every vertex in the closed domain
    # (before the corners were restored these two lost a corner: 0.039 m and 0.144 m to the nearest vertex)
    from random_polygons import random_truss_case

    P, _, _ = random_truss_case(seed)
    P = P / np.ptp(P, axis=0).max() * 4.0
    rec, b, _ = make_case(field=field, height="flat", polygon=P, target_vertices=1500)
    mesh, m = quad_extract(_cf(rec), b, QuadExtractOptions(edge_length=0.2))
    Pb = b["polygon"]
    pc = mesh["polygon_corner"]
    assert sorted(pc[pc >= 0].tolist()) == list(range(len(Pb)))
    assert np.array_equal(mesh["V"][pc >= 0, :2], Pb[pc[pc >= 0]])
    fv, fo = mesh["face_vertices"], mesh["face_offsets"]
    area = sum(shapely.Polygon(mesh["V"][fv[a:c], :2]).area for a, c in zip(fo[:-1], fo[1:]))
    assert area == pytest.approx(shapely.Polygon(Pb).area, rel=1e-9)
    poly = shapely.Polygon(Pb)
    assert shapely.distance(poly, shapely.points(mesh["V"][:, :2])).max() < 1e-12
