"""Rhino .3dm and GeoJSON in and out: BoundaryInput ``source`` against the same polygon typed in JSON,
the engine's path checks and file digest in the cache key, and ExportRhino read back with rhino3dm."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest

rh = pytest.importorskip("rhino3dm")

from nodegraph import api  # noqa: E402
from nodegraph.errors import NodeError, ValidationErrors  # noqa: E402
from nodegraph.testing import run_node  # noqa: E402
from nodes.export_rhino import ExportRhino  # noqa: E402
from nodes.records import SUPPORT_KINDS  # noqa: E402
from nodes.rhino_io import read_3dm_boundary, read_geojson_boundary, stress_colors  # noqa: E402

# a non-convex hexagon drawn CLOCKWISE (BoundaryInput reorients it), with heights and mixed supports
POLY = [[0.0, 0.0], [0.0, 8.0], [5.0, 6.0], [10.0, 9.0], [12.0, 0.0], [6.0, 2.0]]
Z = [0.0, 0.5, 0.25, 1.0, 0.0, 0.1]
SUPPORT = ["fixed", "none", "free_z", "fixed", "none", "fixed"]  # edge i = (v_i, v_i+1)


def _write_3dm(path, polygon, z, support, *, mode: str, units="Meters", factor=1.0, layer="Boundary"):
    """Written with rhino3dm directly (not with nodes.rhino_io): the closed polyline on ``layer``; the
    supports as edge lines on layers named by their kind (mode "layers"), as user text on edge lines
    ("edge_text") or as a comma list on the polyline ("polyline_text")."""
    m = rh.File3dm()
    m.Settings.ModelUnitSystem = getattr(rh.UnitSystem, units)
    lay = rh.Layer()
    lay.Name = layer
    li = m.Layers.Add(lay)
    other = rh.Layer()
    other.Name = "Sketch"
    si = m.Layers.Add(other)
    pts = [rh.Point3d(x * factor, y * factor, h * factor) for (x, y), h in zip(polygon, z)]
    a = rh.ObjectAttributes()
    a.LayerIndex = li
    if mode == "polyline_text":
        a.SetUserString("support", ",".join(support))
    m.Objects.AddPolyline(pts + pts[:1], a)
    # distractions: a closed square on another layer and an open curve that is no edge
    b = rh.ObjectAttributes()
    b.LayerIndex = si
    sq = [rh.Point3d(100, 100, 0), rh.Point3d(101, 100, 0), rh.Point3d(101, 101, 0), rh.Point3d(100, 100, 0)]
    m.Objects.AddPolyline(sq, b)
    m.Objects.AddLine(rh.Point3d(0, 0, 0), rh.Point3d(3 * factor, 3 * factor, 0), b)
    if mode in ("layers", "edge_text"):
        kind_layer = {}
        for k in sorted(set(support)):
            L = rh.Layer()
            L.Name = k if mode == "layers" else f"edges {k}"
            L.ParentLayerId = m.Layers[li].Id
            kind_layer[k] = m.Layers.Add(L)
        n = len(pts)
        for i, k in enumerate(support):
            e = rh.ObjectAttributes()
            e.LayerIndex = kind_layer[k]
            if mode == "edge_text":
                e.SetUserString("support", k)
            # drawn in either direction
            p, q = (pts[i], pts[(i + 1) % n]) if i % 2 else (pts[(i + 1) % n], pts[i])
            m.Objects.AddLine(p, q, e)
    assert m.Write(str(path), 8)


def _graph(params: dict, name="b") -> dict:
    return {"format": "nodegraph", "format_version": 1, "name": name, "params": {},
            "nodes": {"b": {"type": "BoundaryInput", "params": dict(params, edge_length=0.8)}},
            "outputs": {"mesh": "b.mesh", "boundary": "b.boundary"}}


def _run(tmp_path, params, fname="g.json"):
    p = tmp_path / fname
    p.write_text(json.dumps(_graph(params)))
    return api.run(str(p), use_cache=False).outputs


@pytest.fixture(scope="module")
def typed(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("typed"), {"polygon": POLY, "z": Z, "support": SUPPORT})


def _same(a, b, atol=0.0):
    ma, mb = a["mesh"], b["mesh"]
    assert ma["F"].shape == mb["F"].shape and np.array_equal(ma["F"], mb["F"])
    assert np.allclose(ma["V"], mb["V"], rtol=0, atol=atol)
    assert np.array_equal(ma["vertex_support"], mb["vertex_support"])
    assert np.array_equal(a["boundary"]["support"], b["boundary"]["support"])
    assert np.allclose(a["boundary"]["z"], b["boundary"]["z"], rtol=0, atol=atol)


@pytest.mark.parametrize("mode", ["layers", "edge_text", "polyline_text"])
def test_3dm_boundary_gives_the_typed_mesh(tmp_path, typed, mode):
    _write_3dm(tmp_path / "site.3dm", POLY, Z, SUPPORT, mode=mode)
    got = _run(tmp_path, {"source": "site.3dm"})
    _same(got, typed)
    assert got["boundary"]["reoriented"]  # the clockwise drawing was reoriented like the typed one
    # the mixed kinds really arrived (not a uniform default)
    assert sorted(set(SUPPORT_KINDS[c] for c in got["boundary"]["support"])) == ["fixed", "free_z", "none"]


def test_3dm_in_millimetres_is_converted_to_metres(tmp_path, typed):
    _write_3dm(tmp_path / "mm.3dm", POLY, Z, SUPPORT, mode="layers", units="Millimeters", factor=1000.0)
    _same(_run(tmp_path, {"source": "mm.3dm"}), typed, atol=1e-9)


def test_geojson_boundary_gives_the_typed_mesh(tmp_path, typed):
    ring = [[x, y, h] for (x, y), h in zip(POLY, Z)]
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "roof", "support": SUPPORT},
         "geometry": {"type": "Polygon", "coordinates": [ring + ring[:1]]}},
        {"type": "Feature", "properties": {"name": "other"},
         "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]}}]}
    (tmp_path / "site.geojson").write_text(json.dumps(doc))
    _same(_run(tmp_path, {"source": "site.geojson", "source_layer": "roof"}), typed)
    with pytest.raises(ValueError, match="exactly one Polygon"):
        read_geojson_boundary(doc)
    geo = dict(doc, crs={"type": "name", "properties": {"name": "urn:ogc:def:crs:OGC:1.3:CRS84"}})
    with pytest.raises(ValueError, match="geographic"):
        read_geojson_boundary(geo, "roof")


def test_source_paths_leaving_the_graph_folder_are_refused(tmp_path):
    inner = tmp_path / "project"
    inner.mkdir()
    _write_3dm(tmp_path / "outside.3dm", POLY, Z, SUPPORT, mode="layers")
    os.symlink(tmp_path / "outside.3dm", inner / "link.3dm")
    cases = (("../outside.3dm", "outside"), ("link.3dm", "outside"), (str(tmp_path / "outside.3dm"), "relative"),
             ("nope.3dm", "not found"))
    for bad, what in cases:
        g = inner / "g.json"
        g.write_text(json.dumps(_graph({"source": bad})))
        with pytest.raises(ValidationErrors) as e:
            api.run(str(g), use_cache=False)
        err = e.value.errors[0]
        assert err.node == "b" and err.pointer == "/nodes/b/params/source" and what in str(err), str(err)
    # a symlink that stays inside is fine
    _write_3dm(inner / "real.3dm", POLY, Z, SUPPORT, mode="layers")
    os.symlink(inner / "real.3dm", inner / "alias.3dm")
    g.write_text(json.dumps(_graph({"source": "alias.3dm"})))
    assert api.run(str(g), use_cache=False).outputs["mesh"]["F"].shape[0] > 0


def test_source_and_polygon_together_or_neither_are_errors(tmp_path):
    _write_3dm(tmp_path / "site.3dm", POLY, Z, SUPPORT, mode="layers")
    # both or neither: refused at validation, before anything runs
    with pytest.raises(ValidationErrors) as e:
        _run(tmp_path, {"source": "site.3dm", "polygon": POLY})
    assert [x.pointer for x in e.value.errors] == ["/nodes/b/params/source"]
    with pytest.raises(ValidationErrors) as e:
        _run(tmp_path, {"z": 0.0})
    assert [x.pointer for x in e.value.errors] == ["/nodes/b/params/polygon"]
    with pytest.raises(NodeError, match="layer 'Roof'") as e:
        _run(tmp_path, {"source": "site.3dm", "source_layer": "Roof"})
    assert e.value.pointer == "/nodes/b/params/source_layer"


def test_file_digest_is_in_the_cache_key(tmp_path):
    _write_3dm(tmp_path / "site.3dm", POLY, Z, SUPPORT, mode="layers")
    g = tmp_path / "g.json"
    g.write_text(json.dumps(_graph({"source": "site.3dm"})))
    cache = tmp_path / "cache"
    first = api.run(str(g), cache_dir=cache).report["nodes"]["b"]
    assert first["cache"] == "miss"
    assert api.plan(str(g), cache_dir=cache)[0].action == "cached"
    moved = [p if i != 3 else [10.0, 10.0] for i, p in enumerate(POLY)]  # vertex 3 moved in "Rhino"
    _write_3dm(tmp_path / "site.3dm", moved, Z, SUPPORT, mode="layers")
    assert api.plan(str(g), cache_dir=cache)[0].action == "compute"
    again = api.run(str(g), cache_dir=cache)
    assert again.report["nodes"]["b"]["cache"] == "miss" and again.report["nodes"]["b"]["key"] != first["key"]
    assert np.allclose(again.outputs["boundary"]["polygon"][3], [10.0, 10.0])  # reorientation keeps vertex 3


# ------------------------------------------------------------------------------------------------
# export
# ------------------------------------------------------------------------------------------------
def _records(with_fem_extras: bool):
    """A 2 x 1 grid of quads (6 vertices, 7 members, 2 panels), supported at the four corners."""
    V = np.array([[0, 0, 0], [2, 0, 0], [4, 0, 0], [0, 2, 0], [2, 2, 0.5], [4, 2, 0]], float)
    E = np.array([[0, 1], [1, 2], [3, 4], [4, 5], [0, 3], [1, 4], [2, 5]], np.int64)
    m = len(E)
    supported = np.array([1, 0, 1, 1, 0, 1], bool)
    structure = {"V": V, "edges": E, "face_vertices": np.array([0, 1, 4, 3, 1, 2, 5, 4], np.int64),
                 "face_offsets": np.array([0, 4, 8], np.int64), "supported": supported,
                 "vertex_support": np.where(supported, 2, -1).astype(np.int8),
                 "axial_force": np.linspace(-3000.0, 3000.0, m), "planarity": np.array([0.01, 0.02])}
    sections = np.array(["CHS 48.3x2.3", "CHS 60.3x2", "CHS 48.3x2.3", "CHS 60.3x2", "CHS 48.3x2.3",
                         "CHS 88.9x2", "CHS 48.3x2.3"])
    od = np.array([float(s.split()[1].split("x")[0]) / 1e3 for s in sections])
    wt = np.array([float(s.split("x")[1]) / 1e3 for s in sections])
    sizing = {"section": sections, "outer_diameter": od, "wall_thickness": wt,
              "utilization": np.linspace(0.1, 0.7, m)}
    fem = {"displacement": np.tile([0.0, 0.0, -0.001], (6, 1)), "axial_force": np.full(m, 1234.0),
           "utilization": np.linspace(0.2, 0.8, m)}
    if with_fem_extras:
        fem.update(axial_force_governing=np.arange(m) * 1000.0 - 2500.0,
                   governing_combination=np.array([0, 1, 1, 0, 1, 0, 1]),
                   combination_names=["ULS dead", "ULS dead+snow"],
                   buckling_mode=np.c_[np.zeros((6, 2)), np.array([0, 0.5, 0, 0, 1.0, 0])])
    field = {"V": V, "F": np.array([[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4]], np.int64),
             "sigma1": np.array([1000.0, 0, 0, 0, 0, 200]), "sigma2": np.array([0, -50, -4000.0, 0, -10, 0])}
    boundary = {"polygon": V[[0, 2, 5, 3], :2], "z": np.zeros(4), "support": np.array([2, 0, 2, 1], np.int8)}
    return structure, sizing, fem, field, boundary


def _read(tmp_path, out):
    f = out["model"]
    assert f["media_type"] == "model/vnd.3dm" and f["name"] == "roof.3dm"
    path = tmp_path / f["name"]
    path.write_bytes(np.asarray(f["data"], np.uint8).tobytes())
    model = rh.File3dm.Read(str(path))
    layers = {L.Index: str(L.FullPath) for L in model.Layers}
    by_layer: dict[str, list] = {}
    for o in model.Objects:
        by_layer.setdefault(layers[o.Attributes.LayerIndex], []).append(o)
    strings = dict(model.Strings[i] for i in range(len(model.Strings)))
    return model, by_layer, strings


def test_export_layers_counts_units_and_user_strings(tmp_path):
    s, z, fem, field, b = _records(with_fem_extras=True)
    out, metrics = run_node(ExportRhino, {"structure": s, "sizing": z, "fem": fem, "field": field, "boundary": b},
                            {"filename": "roof.3dm", "pipes": True, "graph_name": "roof", "graph_hash": "abc123"})
    model, by, strings = _read(tmp_path, out)
    assert model.Settings.ModelUnitSystem == rh.UnitSystem.Meters
    sections = sorted(set(z["section"]))
    assert set(by) == {"Boundary", "Design surface", "Panels", "Supports", "Deformed shape", "Buckling mode",
                       *(f"Members::{n}" for n in sections), *(f"Member pipes::{n}" for n in sections)}
    counts = {k: len(v) for k, v in by.items()}
    assert counts["Boundary"] == 1 and counts["Design surface"] == 1 and counts["Panels"] == 2
    assert counts["Supports"] == 4 and counts["Deformed shape"] == 7 and counts["Buckling mode"] == 7
    for n in sections:
        assert counts[f"Members::{n}"] == counts[f"Member pipes::{n}"] == int(np.sum(z["section"] == n))
    assert strings["graph_hash"] == "abc123" and strings["graph_name"] == "roof"
    assert json.loads(strings["node_versions"])["ExportRhino"] == ExportRhino.version
    assert "kN" in strings["units"] and strings["axial_force_source"] == "fem governing"
    # every member line: geometry and user text against the records
    V, E = s["V"], s["edges"]
    seen = set()
    for lname in (f"Members::{n}" for n in sections):
        for o in by[lname]:
            u = dict(o.Attributes.GetUserStrings())
            i = int(u["member_id"])
            seen.add(i)
            line = o.Geometry.Line
            ends = np.array([[line.From.X, line.From.Y, line.From.Z], [line.To.X, line.To.Y, line.To.Z]])
            assert np.allclose(ends, V[E[i]], atol=1e-12)
            assert lname == f"Members::{z['section'][i]}" and u["section"] == z["section"][i]
            assert float(u["outer_diameter_mm"]) == pytest.approx(z["outer_diameter"][i] * 1e3, rel=1e-6)
            assert float(u["wall_thickness_mm"]) == pytest.approx(z["wall_thickness"][i] * 1e3, rel=1e-6)
            assert float(u["length_m"]) == pytest.approx(np.linalg.norm(V[E[i, 1]] - V[E[i, 0]]), rel=1e-6)
            # governing combination's force (not the structure's, not fem axial_force), in kN
            assert float(u["axial_force_kN"]) == pytest.approx(fem["axial_force_governing"][i] / 1e3, rel=1e-6,
                                                               abs=1e-9)
            assert float(u["utilization"]) == pytest.approx(fem["utilization"][i], rel=1e-6)
            assert u["governing_combination"] == fem["combination_names"][fem["governing_combination"][i]]
    assert seen == set(range(len(E)))
    # pipes: closed tubes of the section's radius around the member axis
    for o in by[f"Member pipes::{sections[0]}"]:
        i = int(o.Attributes.GetUserString("member_id"))
        P = np.array([[p.X, p.Y, p.Z] for p in o.Geometry.Vertices.ToPoint3dArray()])
        a, d = V[E[i, 0]], V[E[i, 1]] - V[E[i, 0]]
        d = d / np.linalg.norm(d)
        r = np.linalg.norm(np.cross(P - a, d), axis=1)
        ring = r > 1e-9
        assert np.allclose(r[ring], z["outer_diameter"][i] / 2, rtol=1e-9)  # double-precision mesh vertices
    # buckling mode scaled to a largest move of buckling_scale (1 m) at vertex 4
    bm = {int(o.Attributes.GetUserString("member_id")): o.Geometry.Line for o in by["Buckling mode"]}
    assert bm[2].To.Z == pytest.approx(V[4, 2] + 1.0)  # member 2 = (3, 4)
    # deformed: displacements x deformed_scale (1)
    dm = {int(o.Attributes.GetUserString("member_id")): o.Geometry.Line for o in by["Deformed shape"]}
    assert dm[0].From.Z == pytest.approx(-0.001)
    # supports and boundary
    sup = sorted(int(o.Attributes.GetUserString("vertex_id")) for o in by["Supports"])
    assert sup == [0, 2, 3, 5]
    assert by["Boundary"][0].Attributes.GetUserString("support") == "fixed,none,fixed,free_z"
    # and the exported file is a valid boundary source again (member lines on the edges are ignored)
    back = read_3dm_boundary(tmp_path / "roof.3dm")
    assert np.allclose(back["polygon"], b["polygon"]) and back["support"] == ["fixed", "none", "fixed", "free_z"]
    # panels: one face each on the panel's corners
    for o in by["Panels"]:
        f = int(o.Attributes.GetUserString("panel_id"))
        ids = s["face_vertices"][s["face_offsets"][f]:s["face_offsets"][f + 1]]
        P = np.array([[p.X, p.Y, p.Z] for p in o.Geometry.Vertices.ToPoint3dArray()])
        assert o.Geometry.Faces.Count == 1 and np.allclose(P, V[ids])
    assert metrics["members"] == 7 and metrics["panels"] == 2 and metrics["has_buckling_mode"]


def test_export_without_sizing_uses_the_structure_forces(tmp_path):
    s, _, _, _, _ = _records(False)
    out, _ = run_node(ExportRhino, {"structure": s}, {"filename": "roof.3dm"})
    model, by, strings = _read(tmp_path, out)
    assert set(by) == {"Members::unsized", "Panels", "Supports"}
    forces = {int(o.Attributes.GetUserString("member_id")): float(o.Attributes.GetUserString("axial_force_kN"))
              for o in by["Members::unsized"]}
    assert np.allclose([forces[i] for i in range(7)], s["axial_force"] / 1e3)
    assert strings["graph_hash"] == "unknown" and strings["axial_force_source"] == "structure"
    # the FEM's plain axial_force when it has no governing combination
    s, z, fem, _, _ = _records(False)
    out, _ = run_node(ExportRhino, {"structure": s, "sizing": z, "fem": fem}, {"filename": "roof.3dm"})
    _, by, strings = _read(tmp_path, out)
    vals = [float(o.Attributes.GetUserString("axial_force_kN")) for k, v in by.items() if k.startswith("Members")
            for o in v]
    assert np.allclose(vals, 1.234) and strings["axial_force_source"] == "fem"
    with pytest.raises(NodeError) as e:
        run_node(ExportRhino, {"structure": s}, {"filename": "../x.3dm"})
    assert e.value.param == "filename"


def test_stress_colours():
    c, scale = stress_colors(np.array([4.0, 0.0, 1.0, 2.0]), np.array([0.0, -4.0, -3.0, 0.0]))
    assert scale == 4.0
    assert c[0].tolist() == [255, 0, 0] and c[1].tolist() == [0, 0, 255]  # full tension red, compression blue
    assert c[2].tolist() == [64, 64, 255]  # dominant -3 of 4: blue, 1/4 faded
    assert c[3].tolist() == [255, 128, 128]  # +2 of 4: half-way red
