"""USD export: validation, metadata, member count/radii/attributes and orientation against the structure."""
from __future__ import annotations

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Gf, Usd, UsdGeom, UsdShade, UsdValidation

from nodegraph.errors import NodeError
from nodegraph.testing import run_node
from nodes.export_usd import ExportUSD, member_frames, unit_tube
from nodes.geometry.frames import quat_rotate, quat_z_to
from viewer import samples

SHIFT = np.array([1000.3, 2000.7, 5.0])  # site coordinates: exercises the local-origin translate


@pytest.fixture(scope="module")
def records():
    s = samples.sample_structure(6)
    s["V"] = s["V"] + SHIFT
    z = samples.sample_sizing(s)
    f = samples.sample_fem(s)
    fld = samples.sample_stress_field(8)
    fld["V"] = fld["V"] + SHIFT
    b = samples.sample_boundary()
    b["polygon"] = b["polygon"] + SHIFT[:2]
    b["z"] = b["z"] + SHIFT[2]
    return s, z, f, fld, b


def _export(tmp_path, records, name="scene.usdc", **params):
    s, z, f, fld, b = records
    out, metrics = run_node(ExportUSD, inputs={"structure": s, "sizing": z, "fem": f, "field": fld, "boundary": b},
                            params={"filename": name, **params})
    usd = out["usd"]
    assert usd["name"] == name and usd["media_type"] == "model/vnd.usd" and usd["data"].dtype == np.uint8
    path = tmp_path / name
    path.write_bytes(usd["data"].tobytes())
    return Usd.Stage.Open(str(path)), metrics, usd


def _validation_errors(stage):
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    return [(e.GetName(), e.GetMessage()) for e in ctx.Validate(stage) if not e.HasNoError()]


def _endpoints_world(xf_rows: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Apply Gf row-vector matrices (n,4,4) to points (n,3) -> (n,3)."""
    ph = np.c_[half, np.ones(len(half))]
    return np.einsum("ni,nij->nj", ph, xf_rows)[:, :3]


def test_quat_z_to_maps_z_onto_direction():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(200, 3))
    d = np.vstack([d, [[0, 0, 1], [0, 0, -1], [1e-12, 0, -1]]])
    d /= np.linalg.norm(d, axis=1)[:, None]
    q = quat_z_to(d)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    rot = quat_rotate(q, np.tile([0.0, 0.0, 1.0], (len(d), 1)))
    assert np.abs(rot - d).max() < 1e-12
    # agrees with Gf's rotation (real part first in the Gf constructor)
    for qi, di in zip(q[:5], d[:5]):
        r = Gf.Rotation(Gf.Quatd(qi[3], Gf.Vec3d(*qi[:3])))
        assert np.allclose(np.array(r.TransformDir(Gf.Vec3d(0, 0, 1))), di, atol=1e-12)


def test_unit_tube_is_closed_oriented_and_has_the_polygon_volume():
    s = 12
    P, counts, idx = unit_tube(s)
    faces = np.split(idx, np.cumsum(counts)[:-1])
    half_edges = [(f[k], f[(k + 1) % len(f)]) for f in faces for k in range(len(f))]
    assert len(set(half_edges)) == len(half_edges)  # consistently oriented: no half-edge twice
    assert all((b, a) in set(half_edges) for a, b in half_edges)  # closed: every half-edge has its twin
    # divergence theorem: V = 1/6 sum over triangles of p0 . (p1 x p2) (fan-triangulated faces)
    vol = sum(np.dot(P[f[0]], np.cross(P[f[k]], P[f[k + 1]])) for f in faces for k in range(1, len(f) - 1)) / 6
    assert vol == pytest.approx(0.5 * s * np.sin(2 * np.pi / s) * 1.0, rel=1e-12)  # regular s-gon area x length 1
    assert np.allclose(P[:, 2].min(), -0.5) and np.allclose(P[:, 2].max(), 0.5)


@pytest.mark.parametrize("name", ["scene.usdc", "scene.usda"])
def test_stage_passes_validation_and_has_metadata(tmp_path, records, name):
    stage, metrics, _ = _export(tmp_path, records, name, graph_name="dome", graph_hash="abc123")
    assert _validation_errors(stage) == []
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    world = stage.GetDefaultPrim()
    assert world.GetPath() == "/World" and Usd.ModelAPI(world).GetKind() == "assembly"
    info = stage.GetRootLayer().customLayerData
    assert info["graphName"] == "dome" and info["graphHash"] == "abc123"
    assert info["runTime"] == "unknown" and "units" in info and info["nodegraphVersion"]
    assert metrics["members"] == len(records[0]["edges"])


def test_instancer_members_match_structure(tmp_path, records):
    s, z, _, _, _ = records
    stage, _, _ = _export(tmp_path, records)
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Members/Instancer"))
    m = len(s["edges"])
    t = Usd.TimeCode.Default()
    assert len(inst.GetProtoIndicesAttr().Get(t)) == m
    scales = np.array(inst.GetScalesAttr().Get(t))
    assert np.allclose(scales[:, 0], z["outer_diameter"] / 2, rtol=1e-6)
    assert np.allclose(scales[:, 1], z["outer_diameter"] / 2, rtol=1e-6)
    L = np.linalg.norm(s["V"][s["edges"][:, 1]] - s["V"][s["edges"][:, 0]], axis=1)
    assert np.allclose(scales[:, 2], L, rtol=1e-6)
    pv = UsdGeom.PrimvarsAPI(inst.GetPrim())
    assert np.array_equal(np.array(pv.GetPrimvar("axialForce").Get()), s["axial_force"])
    assert list(pv.GetPrimvar("section").ComputeFlattened()) == list(z["section"])
    assert np.allclose(np.array(pv.GetPrimvar("utilization").Get()), z["utilization"], rtol=1e-6)
    assert np.allclose(np.array(pv.GetPrimvar("length").Get()), L)
    assert pv.GetPrimvar("axialForce").GetInterpolation() == UsdGeom.Tokens.vertex
    # prototype choice by sign, and its material colour: red tension, blue compression
    protos = inst.GetPrototypesRel().GetTargets()
    proto_index = np.array(inst.GetProtoIndicesAttr().Get())
    for k, target in enumerate(protos):
        mat, _ = UsdShade.MaterialBindingAPI(stage.GetPrimAtPath(target)).ComputeBoundMaterial()
        shader = UsdShade.Shader(stage.GetPrimAtPath(mat.GetPath().AppendChild("PreviewSurface")))
        rgb = np.array(shader.GetInput("diffuseColor").Get())
        sel = s["axial_force"][proto_index == k]
        assert len(sel)
        if rgb[0] > rgb[2]:
            assert np.all(sel >= 0)
        else:
            assert np.all(sel < 0)


@pytest.mark.parametrize("drop_quatf", [False, True])
def test_instance_transforms_map_tube_ends_to_member_ends(tmp_path, records, drop_quatf):
    s = records[0]
    stage, _, _ = _export(tmp_path, records)
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Members/Instancer"))
    if drop_quatf:  # what a consumer reading only the half-precision quaternions gets (e.g. Blender)
        inst.GetPrim().RemoveProperty("orientationsf")
    t = Usd.TimeCode.Default()
    xf = np.array([np.array(x) for x in inst.ComputeInstanceTransformsAtTime(t, t)])
    world = np.array(inst.ComputeLocalToWorldTransform(t))
    xf = xf @ world
    m = len(s["edges"])
    top = _endpoints_world(xf, np.tile([0, 0, 0.5], (m, 1)))
    bot = _endpoints_world(xf, np.tile([0, 0, -0.5], (m, 1)))
    L = np.linalg.norm(s["V"][s["edges"][:, 1]] - s["V"][s["edges"][:, 0]], axis=1)
    err = np.maximum(np.linalg.norm(top - s["V"][s["edges"][:, 1]], axis=1),
                     np.linalg.norm(bot - s["V"][s["edges"][:, 0]], axis=1))
    tol = 1e-3 * L if drop_quatf else 1e-5 * L + 1e-4  # float16 quaternions; float32 points at 1 km offsets
    assert np.all(err < tol), err.max()
    # the radial direction stays radial: (1, 0, 0) of the tube ends at distance r from the axis
    side = _endpoints_world(xf, np.tile([1.0, 0, 0], (m, 1)))
    mid = 0.5 * (s["V"][s["edges"][:, 0]] + s["V"][s["edges"][:, 1]])
    axis = (s["V"][s["edges"][:, 1]] - s["V"][s["edges"][:, 0]]) / L[:, None]
    r = records[1]["outer_diameter"] / 2
    assert np.allclose(np.abs(np.einsum("ij,ij->i", side - mid, axis)), 0, atol=2e-3 if drop_quatf else 1e-4)
    assert np.allclose(np.linalg.norm(side - mid, axis=1), r, rtol=1e-2 if drop_quatf else 1e-4)


def test_prims_mode_members(tmp_path, records):
    s, z, _, _, _ = records
    stage, _, _ = _export(tmp_path, records, "scene.usda", member_mode="prims")
    assert _validation_errors(stage) == []
    members = stage.GetPrimAtPath("/World/Members")
    cyl = [p for p in members.GetChildren() if p.IsA(UsdGeom.Cylinder)]
    assert len(cyl) == len(s["edges"])
    cache = UsdGeom.XformCache()
    for i, p in enumerate(cyl):
        c = UsdGeom.Cylinder(p)
        h, r = c.GetHeightAttr().Get(), c.GetRadiusAttr().Get()
        assert r == pytest.approx(z["outer_diameter"][i] / 2)
        M = np.array(cache.GetLocalToWorldTransform(p))
        ends = _endpoints_world(np.stack([M, M]), np.array([[0, 0, h / 2], [0, 0, -h / 2]]))
        a, b = s["V"][s["edges"][i]]
        assert np.linalg.norm(ends[0] - b) < 1e-4 and np.linalg.norm(ends[1] - a) < 1e-4
        assert p.GetAttribute("userProperties:axialForce").Get() == s["axial_force"][i]
        assert p.GetAttribute("userProperties:section").Get() == z["section"][i]
        # DCC importers (Blender: mesh-data custom properties) take only *custom* userProperties:* attributes
        assert p.GetAttribute("userProperties:axialForce").IsCustom()
        ext = np.array(c.GetExtentAttr().Get())
        assert np.allclose(ext[1], [r, r, h / 2], rtol=1e-6)


def test_panels_surface_boundary(tmp_path, records):
    s, _, _, fld, b = records
    stage, _, _ = _export(tmp_path, records)
    t = Usd.TimeCode.Default()
    world = np.array(UsdGeom.Xformable(stage.GetPrimAtPath("/World")).ComputeLocalToWorldTransform(t))
    panels = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Panels"))
    counts = np.array(panels.GetFaceVertexCountsAttr().Get())
    assert np.array_equal(counts, np.diff(s["face_offsets"]))
    P = np.array(panels.GetPointsAttr().Get(), float) + world[3, :3]
    assert np.abs(P - s["V"][s["face_vertices"]]).max() < 1e-4
    plan = UsdGeom.PrimvarsAPI(panels.GetPrim()).GetPrimvar("planarity")
    assert plan.GetInterpolation() == UsdGeom.Tokens.uniform
    assert np.allclose(np.array(plan.Get()), s["planarity"], rtol=1e-5, atol=1e-9)
    mat, _ = UsdShade.MaterialBindingAPI(panels.GetPrim()).ComputeBoundMaterial()
    assert mat.GetPath().name == "Glass"
    surf = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Surface"))
    pvs = UsdGeom.PrimvarsAPI(surf.GetPrim())
    assert np.allclose(np.array(pvs.GetPrimvar("sigma1").Get()), fld["sigma1"], rtol=1e-6)
    assert np.allclose(np.array(pvs.GetPrimvar("sigma2").Get()), fld["sigma2"], rtol=1e-6)
    assert len(surf.GetFaceVertexCountsAttr().Get()) == len(fld["F"])
    curve = UsdGeom.BasisCurves(stage.GetPrimAtPath("/World/Boundary"))
    assert np.abs(np.array(curve.GetPointsAttr().Get())[:, :2] + world[3, :2] - b["polygon"]).max() < 1e-4
    sup = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Supports"))
    assert len(sup.GetPositionsAttr().Get()) == int(s["supported"].sum())


def test_deformed_variant(tmp_path, records):
    s, _, f, _, _ = records
    k = 40.0
    stage, _, _ = _export(tmp_path, records, deformed_scale=k)
    world = stage.GetPrimAtPath("/World")
    vset = world.GetVariantSets().GetVariantSet("fem")
    assert vset.GetVariantSelection() == "design" and not stage.GetPrimAtPath("/World/Deformed")
    vset.SetVariantSelection("deformed")
    dp = stage.GetPrimAtPath("/World/Deformed")
    assert dp and dp.GetAttribute("nodegraph:deformedScale").Get() == k
    assert UsdGeom.Imageable(stage.GetPrimAtPath("/World/Members")).ComputeVisibility() == UsdGeom.Tokens.invisible
    inst = UsdGeom.PointInstancer(dp)
    t = Usd.TimeCode.Default()
    xf = np.array([np.array(x) for x in inst.ComputeInstanceTransformsAtTime(t, t)]) @ np.array(
        inst.ComputeLocalToWorldTransform(t))
    Vd = s["V"] + k * f["displacement"]
    m = len(s["edges"])
    top = _endpoints_world(xf, np.tile([0, 0, 0.5], (m, 1)))
    assert np.abs(top - Vd[s["edges"][:, 1]]).max() < 1e-3
    assert np.abs(top - s["V"][s["edges"][:, 1]]).max() > 0.5 * k * np.abs(f["displacement"]).max()
    # the panels are displaced with their corner vertices, by the same magnification
    pan = UsdGeom.Mesh(stage.GetPrimAtPath("/World/DeformedPanels"))
    M = np.array(pan.ComputeLocalToWorldTransform(t))
    P = np.array(pan.GetPointsAttr().Get()) @ M[:3, :3] + M[3, :3]
    fv = s["face_vertices"]
    assert np.abs(P - Vd[fv]).max() < 1e-3
    assert np.abs(P - s["V"][fv]).max() > 0.5 * k * np.abs(f["displacement"][fv]).max()
    assert UsdGeom.Imageable(stage.GetPrimAtPath("/World/Panels")).ComputeVisibility() == UsdGeom.Tokens.invisible
    vset.SetVariantSelection("design")
    assert not stage.GetPrimAtPath("/World/DeformedPanels")


def test_without_sizing_uses_default_radius_and_rejects_bad_names(tmp_path):
    s = samples.sample_structure(4)
    out, _ = run_node(ExportUSD, inputs={"structure": s}, params={"default_radius": 0.05})
    p = tmp_path / "s.usdc"
    p.write_bytes(out["usd"]["data"].tobytes())
    stage = Usd.Stage.Open(str(p))
    assert _validation_errors(stage) == []
    scales = np.array(UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Members/Instancer")).GetScalesAttr().Get())
    assert np.allclose(scales[:, :2], 0.05)
    # deterministic bytes (the node is pure and cacheable)
    out2, _ = run_node(ExportUSD, inputs={"structure": s}, params={"default_radius": 0.05})
    assert out2["usd"]["data"].tobytes() == out["usd"]["data"].tobytes()
    with pytest.raises(NodeError):
        run_node(ExportUSD, inputs={"structure": s}, params={"filename": "../x.usdc"})
    with pytest.raises(NodeError):
        run_node(ExportUSD, inputs={"structure": s}, params={"filename": "x.obj"})


def test_member_frames_reject_zero_length():
    V = np.zeros((2, 3))
    with pytest.raises(ValueError):
        member_frames(V, np.array([[0, 1]]), np.array([0.1]))


# ------------------------------------------------------------------------------------------------
# FEM colours, governing combinations and the buckling-mode variant (FEMResult with stability fields)
@pytest.fixture(scope="module")
def stability_records(records):
    s, z, _, fld, b = records
    f = samples.sample_fem(s, stability=True)
    return s, z, f, fld, b


def _proto_sign(stage, inst):
    """+1 (tension material, red) or -1 (compression, blue) per instance, read from the bound materials."""
    sign = []
    for target in inst.GetPrototypesRel().GetTargets():
        mat, _ = UsdShade.MaterialBindingAPI(stage.GetPrimAtPath(target)).ComputeBoundMaterial()
        rgb = np.array(UsdShade.Shader(stage.GetPrimAtPath(mat.GetPath().AppendChild("PreviewSurface")))
                       .GetInput("diffuseColor").Get())
        sign.append(1 if rgb[0] > rgb[2] else -1)
    return np.array(sign)[np.array(inst.GetProtoIndicesAttr().Get())]


def test_member_colours_follow_the_fem_governing_force(tmp_path, stability_records):
    s, _, f, _, _ = stability_records
    stage, metrics, _ = _export(tmp_path, stability_records)
    assert _validation_errors(stage) == []
    inst = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Members/Instancer"))
    colour = _proto_sign(stage, inst)
    gov = f["axial_force_governing"]
    # the sample is built so that a part of the members changes sign between Planarize and the FEM
    differs = (gov >= 0) != (s["axial_force"] >= 0)
    assert 0.1 < differs.mean() < 0.9
    assert np.array_equal(colour, np.where(gov >= 0, 1, -1))
    assert metrics["colour_force"] == "fem_governing"
    assert metrics["sign_differs_from_planarize_fraction"] == pytest.approx(differs.mean())
    assert stage.GetPrimAtPath("/World/Members").GetAttribute("nodegraph:colourForce").Get() == "fem_governing"
    pv = UsdGeom.PrimvarsAPI(inst.GetPrim())
    assert np.array_equal(np.array(pv.GetPrimvar("governingAxialForce").Get()), gov)
    assert np.array_equal(np.array(pv.GetPrimvar("axialForce").Get()), s["axial_force"])  # Planarize's, kept
    assert np.array_equal(np.array(pv.GetPrimvar("governingCombination").Get()), f["governing_combination"])
    names = list(pv.GetPrimvar("governingCombinationName").ComputeFlattened())
    assert names == [f["combination_names"][k] for k in f["governing_combination"]]
    assert pv.GetPrimvar("governingCombination").GetInterpolation() == UsdGeom.Tokens.vertex
    members = stage.GetPrimAtPath("/World/Members")
    assert list(members.GetAttribute("nodegraph:combinationNames").Get()) == f["combination_names"]
    assert np.allclose(np.array(members.GetAttribute("nodegraph:alphaCr").Get()), f["alpha_cr"])


def test_without_governing_fields_colours_follow_the_fem_axial_force(tmp_path, records):
    s, z, f, fld, b = records
    f2 = dict(f, axial_force=-f["axial_force"])  # a FEM that disagrees with Planarize on every member
    out, metrics = run_node(ExportUSD, inputs={"structure": s, "sizing": z, "fem": f2}, params={})
    path = tmp_path / "s.usdc"
    path.write_bytes(out["usd"]["data"].tobytes())
    stage = Usd.Stage.Open(str(path))
    colour = _proto_sign(stage, UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Members/Instancer")))
    assert np.array_equal(colour, np.where(f2["axial_force"] >= 0, 1, -1))
    assert metrics["colour_force"] == "fem" and not metrics["has_buckling_variant"]
    # no FEM: Planarize's sign
    out, metrics = run_node(ExportUSD, inputs={"structure": s}, params={})
    path = tmp_path / "no_fem.usdc"  # a new file: the stage above still holds the first one open
    path.write_bytes(out["usd"]["data"].tobytes())
    stage = Usd.Stage.Open(str(path))
    colour = _proto_sign(stage, UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Members/Instancer")))
    assert np.array_equal(colour, np.where(s["axial_force"] >= 0, 1, -1)) and metrics["colour_force"] == "planarize"


def test_buckling_mode_variant(tmp_path, stability_records):
    s, _, f, _, _ = stability_records
    k = 0.08
    stage, metrics, _ = _export(tmp_path, stability_records, "scene.usda", buckling_scale_rel_span=k)
    assert metrics["has_buckling_variant"] and metrics["buckling_alpha_cr"] == 4.2
    world = stage.GetPrimAtPath("/World")
    vset = world.GetVariantSets().GetVariantSet("fem")
    assert set(vset.GetVariantNames()) == {"design", "deformed", "buckling"}
    assert vset.GetVariantSelection() == "design" and not stage.GetPrimAtPath("/World/BucklingMode")
    assert stage.GetRootLayer().customLayerData["bucklingAlphaCr"] == 4.2
    vset.SetVariantSelection("buckling")
    assert _validation_errors(stage) == []
    bp = stage.GetPrimAtPath("/World/BucklingMode")
    assert bp and not stage.GetPrimAtPath("/World/Deformed")
    assert bp.GetAttribute("nodegraph:alphaCr").Get() == 4.2 and bp.GetCustomDataByKey("alphaCr") == 4.2
    span = np.linalg.norm(np.ptp(s["V"][:, :2], axis=0))
    amp = bp.GetAttribute("nodegraph:bucklingAmplitude").Get()
    assert amp == pytest.approx(k * span) and bp.GetAttribute("nodegraph:bucklingScaleRelSpan").Get() == k
    assert UsdGeom.Imageable(stage.GetPrimAtPath("/World/Members")).ComputeVisibility() == UsdGeom.Tokens.invisible
    # the members' ends are the vertices moved by amp x mode (max norm 1)
    inst = UsdGeom.PointInstancer(bp)
    t = Usd.TimeCode.Default()
    xf = np.array([np.array(x) for x in inst.ComputeInstanceTransformsAtTime(t, t)]) @ np.array(
        inst.ComputeLocalToWorldTransform(t))
    m = len(s["edges"])
    Vb = s["V"] + amp * f["buckling_mode"]
    top = _endpoints_world(xf, np.tile([0, 0, 0.5], (m, 1)))
    bot = _endpoints_world(xf, np.tile([0, 0, -0.5], (m, 1)))
    assert np.abs(top - Vb[s["edges"][:, 1]]).max() < 1e-3 and np.abs(bot - Vb[s["edges"][:, 0]]).max() < 1e-3
    assert np.abs(top - s["V"][s["edges"][:, 1]]).max() > 0.5 * amp
    pan = UsdGeom.Mesh(stage.GetPrimAtPath("/World/BucklingPanels"))
    M = np.array(pan.ComputeLocalToWorldTransform(t))
    P = np.array(pan.GetPointsAttr().Get()) @ M[:3, :3] + M[3, :3]
    assert np.abs(P - Vb[s["face_vertices"]]).max() < 1e-3
    vset.SetVariantSelection("deformed")
    assert stage.GetPrimAtPath("/World/Deformed") and not stage.GetPrimAtPath("/World/BucklingMode")


def test_prims_mode_colours_and_governing_properties(tmp_path, stability_records):
    s, _, f, _, _ = stability_records
    stage, _, _ = _export(tmp_path, stability_records, "scene.usda", member_mode="prims")
    cyl = [p for p in stage.GetPrimAtPath("/World/Members").GetChildren() if p.IsA(UsdGeom.Cylinder)]
    gov = f["axial_force_governing"]
    for i, p in enumerate(cyl):
        mat, _ = UsdShade.MaterialBindingAPI(p).ComputeBoundMaterial()
        assert mat.GetPath().name == ("Tension" if gov[i] >= 0 else "Compression")
        assert p.GetAttribute("userProperties:governingAxialForce").Get() == gov[i]
        assert p.GetAttribute("userProperties:governingCombinationName").Get() == \
            f["combination_names"][f["governing_combination"][i]]


def test_bad_fem_stability_fields_are_node_errors(records):
    s, z, _, _, _ = records
    f = samples.sample_fem(s, stability=True)
    for bad in ({"axial_force_governing": f["axial_force_governing"][:-1]},
                {"governing_combination": np.full(len(s["edges"]), 7, np.int64)},
                {"buckling_mode": f["buckling_mode"][:-1]}):
        with pytest.raises(NodeError, match="FEMResult"):
            run_node(ExportUSD, inputs={"structure": s, "fem": dict(f, **bad)})
