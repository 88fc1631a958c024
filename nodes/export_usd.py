"""USD export of a structure: boundary, design surface, planar panels, sized members, supports, FEM shape.

Stage layout (Z up, metres; ``docs/usd.md`` has the full description)::

    /World                    Xform, kind=assembly, defaultPrim, xformOp:translate = site origin
      Looks/                  Scope of UsdPreviewSurface materials (Tension, Compression, Glass, ...)
      Boundary                BasisCurves (linear, periodic) of the boundary polygon
      Surface                 Mesh of the design surface s(x, y), primvars sigma1, sigma2 (N/m), phi (N*m)
      Panels                  Mesh, one quad (polygon) per panel, unshared vertices, uniform primvar planarity
      Members                 Xform, kind=component
        Instancer             PointInstancer of unit tubes (mode "instancer"), or
        M00000 ...            one Cylinder prim per member with userProperties:* (mode "prims")
      Supports                PointInstancer of pyramids at supported vertices
      Deformed                (variant fem=deformed only) PointInstancer of the displaced members
      DeformedPanels          (variant fem=deformed only) the panels on the displaced vertices
      BucklingMode            (variant fem=buckling only) PointInstancer of the members on the first
                              buckling mode, nodegraph:alphaCr its elastic critical load factor
      BucklingPanels          (variant fem=buckling only) the panels on the buckling mode

Member ``i`` of the instancer is the unit tube (axis +Z, radius 1, length 1, centred) scaled by
``(r_i, r_i, l_i)``, rotated by the unit quaternion taking +Z to the member direction and moved to
the member midpoint; its per-instance primvars (interpolation ``vertex``) carry the axial force
(N, tension positive), section name, utilization and length. Points are float32 relative to the
site origin (a double translate on /World), so that site coordinates keep their precision.

Colour (the prototype, red tension / blue compression) follows the sign of the FEM's axial force of
each member's governing combination (FEMResult ``axial_force_governing``), else the FEM's
``axial_force``, else (no FEM) Planarize's equilibrium force; ``/World/Members``'s
``nodegraph:colourForce`` names the source. The FEM's buckling mode (``buckling_mode``, max norm 1)
is drawn with amplitude ``buckling_scale_rel_span`` x span (the xy bounding-box diagonal of the
vertices), in metres.

Nodes are pure: :func:`build_stage` builds an in-memory stage, :func:`stage_bytes` serializes it,
and :class:`ExportUSD` returns the bytes as a ``File`` record; the engine writes the file.
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import numpy as np

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output
from nodegraph.options import option
from nodes.geometry.frames import member_axes, quat_z_to

__all__ = [
    "SceneOptions",
    "MATERIALS",
    "ExportUSD",
    "build_stage",
    "fem_member_fields",
    "member_frames",
    "stage_bytes",
    "unit_tube",
]

#: UsdPreviewSurface inputs per material: diffuse colour (linear RGB), roughness, metallic, opacity
MATERIALS = {
    "Tension": ((0.80, 0.10, 0.08), 0.4, 0.3, 1.0),
    "Compression": ((0.08, 0.25, 0.80), 0.4, 0.3, 1.0),
    "Glass": ((0.75, 0.88, 0.95), 0.05, 0.0, 0.25),
    "Surface": ((0.70, 0.70, 0.68), 0.8, 0.0, 1.0),
    "Boundary": ((0.10, 0.10, 0.10), 0.6, 0.0, 1.0),
    "Support": ((0.95, 0.65, 0.10), 0.5, 0.0, 1.0),
    "Deformed": ((0.10, 0.65, 0.25), 0.4, 0.3, 1.0),
    "Buckling": ((0.55, 0.15, 0.70), 0.4, 0.3, 1.0),
}


# ------------------------------------------------------------------------------------------------
# pure geometry
# ------------------------------------------------------------------------------------------------
def member_frames(V: np.ndarray, edges: np.ndarray, radius: np.ndarray):
    """Instance transforms of the unit tube for each member: ``(midpoints, quats_xyzw, scales, lengths)``.

    The unit tube's end points (0, 0, +-1/2) map to V[edges[:, 1]] and V[edges[:, 0]]."""
    a, b, axis, length = member_axes(V, edges)
    q = quat_z_to(axis / length[:, None])
    scales = np.c_[radius, radius, length]
    return 0.5 * (a + b), q, scales, length


def unit_tube(segments: int = 16):
    """Closed unit tube mesh: axis +Z, radius 1, z in [-1/2, 1/2], with caps; outward faces.

    Returns ``(points (2s+2,3), face_vertex_counts, face_vertex_indices)``."""
    s = int(segments)
    t = 2 * np.pi * np.arange(s) / s
    ring = np.c_[np.cos(t), np.sin(t)]
    pts = np.vstack([np.c_[ring, np.full(s, -0.5)], np.c_[ring, np.full(s, 0.5)], [[0, 0, -0.5], [0, 0, 0.5]]])
    i = np.arange(s)
    j = (i + 1) % s
    sides = np.c_[i, j, s + j, s + i]  # counter-clockwise seen from outside
    bottom = np.c_[np.full(s, 2 * s), j, i]
    top = np.c_[np.full(s, 2 * s + 1), s + i, s + j]
    counts = np.r_[np.full(s, 4), np.full(2 * s, 3)]
    idx = np.r_[sides.ravel(), bottom.ravel(), top.ravel()]
    return pts, counts.astype(np.int32), idx.astype(np.int32)


def _pyramid():
    """Unit support pyramid: apex at the origin, square base of half-width 1/2 at z = -1."""
    pts = np.array([[0, 0, 0], [-0.5, -0.5, -1], [0.5, -0.5, -1], [0.5, 0.5, -1], [-0.5, 0.5, -1]], float)
    counts = np.array([3, 3, 3, 3, 4], np.int32)
    idx = np.array([0, 1, 2, 0, 2, 3, 0, 3, 4, 0, 4, 1, 1, 4, 3, 2], np.int32)
    return pts, counts, idx


def _member_radius(structure: dict, sizing: dict | None, default_radius: float) -> np.ndarray:
    m = len(structure["edges"])
    if sizing is not None and "outer_diameter" in sizing:
        r = 0.5 * np.asarray(sizing["outer_diameter"], float)
        if r.shape != (m,):
            raise ValueError(f"sizing has {r.shape[0]} members, the structure {m}")
        return r
    return np.full(m, float(default_radius))


# ------------------------------------------------------------------------------------------------
# stage building
# ------------------------------------------------------------------------------------------------
def _vt(arr, kind):
    from pxr import Vt

    a = np.ascontiguousarray(arr)
    return {
        "vec3f": lambda: Vt.Vec3fArray.FromNumpy(a.astype(np.float32)),
        "float": lambda: Vt.FloatArray.FromNumpy(a.astype(np.float32)),
        "double": lambda: Vt.DoubleArray.FromNumpy(a.astype(np.float64)),
        "int": lambda: Vt.IntArray.FromNumpy(a.astype(np.int32)),
        "int64": lambda: Vt.Int64Array.FromNumpy(a.astype(np.int64)),
        "quath": lambda: Vt.QuathArray.FromNumpy(a.astype(np.float16)),
        "quatf": lambda: Vt.QuatfArray.FromNumpy(a.astype(np.float32)),
    }[kind]()


def _make_materials(stage, root):
    from pxr import Gf, Sdf, UsdShade

    looks = stage.DefinePrim(root.AppendChild("Looks"), "Scope")
    out = {}
    for name, (rgb, rough, metal, opacity) in MATERIALS.items():
        mat = UsdShade.Material.Define(stage, looks.GetPath().AppendChild(name))
        sh = UsdShade.Shader.Define(stage, mat.GetPath().AppendChild("PreviewSurface"))
        sh.CreateIdAttr("UsdPreviewSurface")
        sh.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*rgb))
        sh.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(rough)
        sh.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(metal)
        sh.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(opacity)
        if opacity < 1.0:
            sh.CreateInput("ior", Sdf.ValueTypeNames.Float).Set(1.5)
        mat.CreateSurfaceOutput().ConnectToSource(sh.ConnectableAPI(), "surface")
        out[name] = mat
    return out


def _bind(prim, mat):
    from pxr import UsdShade

    UsdShade.MaterialBindingAPI.Apply(prim).Bind(mat)


def _define_mesh(stage, path, points, counts, indices, *, double_sided=False):
    from pxr import UsdGeom

    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(_vt(points, "vec3f"))
    mesh.CreateFaceVertexCountsAttr(_vt(counts, "int"))
    mesh.CreateFaceVertexIndicesAttr(_vt(indices, "int"))
    mesh.CreateSubdivisionSchemeAttr("none")
    mesh.CreateDoubleSidedAttr(bool(double_sided))
    mesh.CreateExtentAttr(UsdGeom.Boundable.ComputeExtentFromPlugins(mesh, 0.0) or _extent(points))
    return mesh


def _extent(points):
    from pxr import Gf, Vt

    p = np.asarray(points, float)
    lo, hi = p.min(axis=0), p.max(axis=0)
    return Vt.Vec3fArray([Gf.Vec3f(*lo), Gf.Vec3f(*hi)])


def _primvar(gprim, name, values, kind, interpolation, type_name):
    from pxr import UsdGeom

    pv = UsdGeom.PrimvarsAPI(gprim.GetPrim()).CreatePrimvar(name, type_name, interpolation)
    pv.Set(_vt(values, kind))
    return pv


def _string_primvar(gprim, name, strings, interpolation):
    """Indexed string primvar: the distinct names once, an index per element."""
    from pxr import Sdf, UsdGeom, Vt

    names, inverse = np.unique(np.asarray(strings).astype(str), return_inverse=True)
    pv = UsdGeom.PrimvarsAPI(gprim.GetPrim()).CreatePrimvar(name, Sdf.ValueTypeNames.StringArray, interpolation)
    pv.Set(Vt.StringArray([str(s) for s in names]))
    pv.SetIndices(_vt(inverse, "int"))
    return pv


def _define_instancer(stage, path, mats, prototypes, proto_index, positions, quats, scales):
    """PointInstancer with Mesh prototypes ``{name: (points, counts, indices, material_name)}``."""
    from pxr import Usd, UsdGeom

    inst = UsdGeom.PointInstancer.Define(stage, path)
    protos = stage.DefinePrim(path.AppendChild("Prototypes"), "Scope")
    targets = []
    for name, (pts, counts, idx, mat) in prototypes.items():
        mesh = _define_mesh(stage, protos.GetPath().AppendChild(name), pts, counts, idx)
        _bind(mesh.GetPrim(), mats[mat])
        targets.append(mesh.GetPath())
    inst.CreatePrototypesRel().SetTargets(targets)
    inst.CreateProtoIndicesAttr(_vt(proto_index, "int"))
    inst.CreatePositionsAttr(_vt(positions, "vec3f"))
    # quath for consumers that read only it (Blender), quatf preferred by USD when both exist
    inst.CreateOrientationsAttr(_vt(quats, "quath"))
    inst.CreateOrientationsfAttr(_vt(quats, "quatf"))
    inst.CreateScalesAttr(_vt(scales, "vec3f"))
    inst.CreateIdsAttr(_vt(np.arange(len(positions)), "int64"))
    t = Usd.TimeCode.Default()
    inst.CreateExtentAttr(inst.ComputeExtentAtTime(t, t))
    return inst


def _member_primvars(inst, data: dict):
    from pxr import Sdf, UsdGeom

    vtx = UsdGeom.Tokens.vertex  # one value per instance on a PointInstancer
    _primvar(inst, "axialForce", data["axial_force"], "double", vtx, Sdf.ValueTypeNames.DoubleArray)
    _primvar(inst, "length", data["length"], "double", vtx, Sdf.ValueTypeNames.DoubleArray)
    _primvar(inst, "radius", data["radius"], "double", vtx, Sdf.ValueTypeNames.DoubleArray)
    _primvar(inst, "memberIndex", np.arange(len(data["length"])), "int", vtx, Sdf.ValueTypeNames.IntArray)
    if data.get("utilization") is not None:
        _primvar(inst, "utilization", data["utilization"], "float", vtx, Sdf.ValueTypeNames.FloatArray)
    if data.get("section") is not None:
        _string_primvar(inst, "section", data["section"], vtx)
    if data.get("fem_axial_force") is not None:
        _primvar(inst, "femAxialForce", data["fem_axial_force"], "double", vtx, Sdf.ValueTypeNames.DoubleArray)
    if data.get("fem_utilization") is not None:
        _primvar(inst, "femUtilization", data["fem_utilization"], "float", vtx, Sdf.ValueTypeNames.FloatArray)
    if data.get("governing_force") is not None:
        _primvar(inst, "governingAxialForce", data["governing_force"], "double", vtx, Sdf.ValueTypeNames.DoubleArray)
    if data.get("governing_index") is not None:
        _primvar(inst, "governingCombination", data["governing_index"], "int", vtx, Sdf.ValueTypeNames.IntArray)
        _string_primvar(inst, "governingCombinationName", data["governing_name"], vtx)


def _member_prims_sdf(layer, parent_path, mats, data, mid, quats, radius, length):
    """One Cylinder prim per member, written as Sdf specs (fast), with userProperties:* attributes."""
    from pxr import Gf, Sdf

    T = Sdf.ValueTypeNames
    parent = layer.GetPrimAtPath(parent_path)
    tension = data["colour_force"] >= 0
    mat_paths = {True: mats["Tension"].GetPath(), False: mats["Compression"].GetPath()}
    section = data.get("section")
    util = data.get("utilization")
    with Sdf.ChangeBlock():
        for i in range(len(length)):
            p = Sdf.PrimSpec(parent, f"M{i:05d}", Sdf.SpecifierDef, "Cylinder")
            p.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["MaterialBindingAPI"]))
            r, L = float(radius[i]), float(length[i])

            def attr(name, tname, value, variability=Sdf.VariabilityVarying, _p=p):
                # schema attributes are not custom; userProperties:* must be declared custom (DCC importers)
                a = Sdf.AttributeSpec(_p, name, tname, variability, declaresCustom=name.startswith("userProperties:"))
                a.default = value
                return a

            attr("axis", T.Token, "Z", Sdf.VariabilityUniform)
            attr("height", T.Double, L)
            attr("radius", T.Double, r)
            attr("extent", T.Float3Array, [Gf.Vec3f(-r, -r, -0.5 * L), Gf.Vec3f(r, r, 0.5 * L)])
            attr("xformOp:translate", T.Double3, Gf.Vec3d(*map(float, mid[i])))
            x, y, z, w = map(float, quats[i])
            attr("xformOp:orient", T.Quatf, Gf.Quatf(w, x, y, z))
            attr("xformOpOrder", T.TokenArray, ["xformOp:translate", "xformOp:orient"], Sdf.VariabilityUniform)
            attr("userProperties:axialForce", T.Double, float(data["axial_force"][i]))
            attr("userProperties:length", T.Double, L)
            attr("userProperties:radius", T.Double, r)
            attr("userProperties:memberIndex", T.Int, i)
            if section is not None:
                attr("userProperties:section", T.String, str(section[i]))
            if util is not None:
                attr("userProperties:utilization", T.Double, float(util[i]))
            if data.get("fem_axial_force") is not None:
                attr("userProperties:femAxialForce", T.Double, float(data["fem_axial_force"][i]))
            if data.get("governing_force") is not None:
                attr("userProperties:governingAxialForce", T.Double, float(data["governing_force"][i]))
            if data.get("governing_index") is not None:
                attr("userProperties:governingCombination", T.Int, int(data["governing_index"][i]))
                attr("userProperties:governingCombinationName", T.String, str(data["governing_name"][i]))
            rel = Sdf.RelationshipSpec(p, "material:binding", False)
            rel.targetPathList.Append(mat_paths[bool(tension[i])])


def fem_member_fields(fem: dict | None, structure_force: np.ndarray, n_vertices: int) -> dict:
    """The FEM fields the scene shows, validated against the structure (m members, n_vertices vertices).

    Returns ``colour_force`` (m,) N, tension positive, whose sign colours the members, and
    ``colour_source``: ``"fem_governing"`` (FEMResult ``axial_force_governing``: each member's axial force in
    its governing combination), ``"fem"`` (FEMResult ``axial_force``) or ``"planarize"`` (no FEM: the
    structure's equilibrium force). Also, where the FEMResult has them: ``governing_force``,
    ``governing_index`` (m,) int and ``governing_name`` (m,) str (from ``governing_combination`` and
    ``combination_names``), ``combination_names`` and ``alpha_cr`` (per combination), ``buckling_mode``
    (nv,3) and ``buckling_alpha_cr``; None where absent."""
    m = len(structure_force)
    out = {"colour_force": np.asarray(structure_force, float), "colour_source": "planarize", "fem_axial_force": None,
           "governing_force": None, "governing_index": None, "governing_name": None, "combination_names": None,
           "alpha_cr": None, "alpha_cr_names": None, "buckling_mode": None, "buckling_alpha_cr": None}
    if fem is None:
        return out

    def per_member(name, dtype):
        a = np.asarray(fem[name], dtype)
        if a.shape != (m,):
            raise ValueError(f"FEMResult {name} has shape {a.shape}, the structure has {m} members")
        return a

    if fem.get("axial_force") is not None:
        out["fem_axial_force"] = per_member("axial_force", float)
        out.update(colour_force=out["fem_axial_force"], colour_source="fem")
    if fem.get("axial_force_governing") is not None:
        out["governing_force"] = per_member("axial_force_governing", float)
        # inf where the second-order analysis found no equilibrium (FEMCheck warns): coloured by the
        # first-order force there
        colour = np.where(np.isfinite(out["governing_force"]), out["governing_force"], out["colour_force"])
        out.update(colour_force=colour, colour_source="fem_governing")
    names = fem.get("combination_names")
    if names is not None:
        out["combination_names"] = [str(x) for x in np.asarray(names).reshape(-1)]
    if fem.get("alpha_cr") is not None:
        # one alpha_cr per ULS combination (FEMCheck: in the order of the ULS names; an SLS combination has
        # no buckling analysis), or per combination when the FEMResult gives no combination_types
        out["alpha_cr"] = np.asarray(fem["alpha_cr"], float).reshape(-1)
        types = fem.get("combination_types")
        if names is not None:
            uls = ([n for n, t in zip(out["combination_names"], types) if str(t).upper() == "ULS"]
                   if types is not None else out["combination_names"])
            if len(out["alpha_cr"]) != len(uls):
                raise ValueError(f"FEMResult alpha_cr has {len(out['alpha_cr'])} values for {len(uls)} "
                                 + ("ULS combinations" if types is not None else "combination_names"))
            out["alpha_cr_names"] = list(uls)
    if fem.get("governing_combination") is not None:
        gi = per_member("governing_combination", np.int64)
        k = len(out["combination_names"]) if names is not None else None
        if k is not None and len(gi) and (gi.min() < 0 or gi.max() >= k):
            raise ValueError(f"FEMResult governing_combination indexes combination {int(gi.max())} of {k}")
        out["governing_index"] = gi
        out["governing_name"] = (np.asarray(out["combination_names"], dtype=object)[gi] if k is not None
                                 else np.array([f"combination {i}" for i in gi], dtype=object))
    if fem.get("buckling_mode") is not None:
        phi = np.asarray(fem["buckling_mode"], float)
        if phi.shape != (n_vertices, 3):
            raise ValueError(f"FEMResult buckling_mode has shape {phi.shape}, the structure's vertices "
                             f"({n_vertices}, 3)")
        out["buckling_mode"] = phi
        a = fem.get("buckling_alpha_cr")
        out["buckling_alpha_cr"] = float(a) if a is not None else (
            float(np.min(out["alpha_cr"])) if out["alpha_cr"] is not None and len(out["alpha_cr"]) else None)
    return out


def _shape_variant(stage, W, mats, tube, name, panels_name, material, Vs, E, radius, fv, fo, doc):
    """Members (PointInstancer of tubes) and panels on displaced vertices ``Vs``; hides the design ones."""
    from pxr import UsdGeom

    m = len(E)
    smid, sq, sscales, _ = member_frames(Vs, E, radius)
    inst = _define_instancer(stage, W.AppendChild(name), mats, {"Tube": (*tube, material)}, np.zeros(m), smid, sq,
                             sscales)
    inst.GetPrim().SetDocumentation(doc)
    if len(fo) > 1:  # the panels follow their corner vertices (the same magnification)
        pan = _define_mesh(stage, W.AppendChild(panels_name), Vs[fv], np.diff(fo), np.arange(len(fv)),
                           double_sided=True)
        _bind(pan.GetPrim(), mats["Glass"])
    for hide in ("Members", "Panels"):
        p = stage.GetPrimAtPath(W.AppendChild(hide))
        if p:
            UsdGeom.Imageable(p).CreateVisibilityAttr(UsdGeom.Tokens.invisible)
    return inst


def _new_stage(origin: np.ndarray, provenance: dict | None, femf: dict):
    """Empty stage (Z up, metres) with /World translated to the site origin, the layer data and the
    materials. Returns ``(stage, root, mats)``."""
    from pxr import Gf, Kind, Usd, UsdGeom

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/World")
    root.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*map(float, origin)))
    stage.SetDefaultPrim(root.GetPrim())
    Usd.ModelAPI(root.GetPrim()).SetKind(Kind.Tokens.assembly)
    info = {"generator": "nodegraph ExportUSD", "units": "SI: m, N, Pa; axial force tension positive",
            "siteOrigin": Gf.Vec3d(*map(float, origin))}
    info.update({k: v for k, v in (provenance or {}).items() if v is not None})
    info["memberColourForce"] = femf["colour_source"]
    if femf["buckling_alpha_cr"] is not None:
        info["bucklingAlphaCr"] = femf["buckling_alpha_cr"]
    stage.GetRootLayer().customLayerData = info
    mats = _make_materials(stage, root.GetPath())
    return stage, root, mats


def _add_boundary(stage, W, mats, boundary: dict, origin: np.ndarray, radius: np.ndarray) -> None:
    """The boundary polygon as a closed linear curve (width = the largest member diameter) with the
    edge support codes."""
    from pxr import Kind, Sdf, Usd, UsdGeom

    P = np.c_[np.asarray(boundary["polygon"], float), np.asarray(boundary["z"], float)] - origin
    curve = UsdGeom.BasisCurves.Define(stage, W.AppendChild("Boundary"))
    curve.CreateTypeAttr(UsdGeom.Tokens.linear)
    curve.CreateWrapAttr(UsdGeom.Tokens.periodic)
    curve.CreatePointsAttr(_vt(P, "vec3f"))
    curve.CreateCurveVertexCountsAttr(_vt([len(P)], "int"))
    width = 2.0 * float(radius.max())
    curve.CreateWidthsAttr(_vt([width], "float"))
    curve.SetWidthsInterpolation(UsdGeom.Tokens.constant)
    curve.CreateExtentAttr(_extent(np.r_[P - width, P + width]))
    curve.GetPrim().CreateAttribute("nodegraph:edgeSupport", Sdf.ValueTypeNames.IntArray).Set(
        _vt(boundary["support"], "int"))
    _bind(curve.GetPrim(), mats["Boundary"])
    Usd.ModelAPI(curve.GetPrim()).SetKind(Kind.Tokens.component)


def _add_surface(stage, W, mats, field: dict, origin: np.ndarray) -> None:
    """The design surface with the principal stresses (N/m), the Airy function (N*m) and the principal
    directions as vertex primvars."""
    from pxr import Kind, Sdf, Usd, UsdGeom

    FV = np.asarray(field["V"], float) - origin
    FF = np.asarray(field["F"], np.int64)
    surf = _define_mesh(stage, W.AppendChild("Surface"), FV, np.full(len(FF), 3), FF.ravel(), double_sided=True)
    T = Sdf.ValueTypeNames
    for name, unit_name in (("sigma1", "sigma1"), ("sigma2", "sigma2"), ("phi", "phi")):
        if name in field:
            _primvar(surf, unit_name, field[name], "float", UsdGeom.Tokens.vertex, T.FloatArray)
    for name in ("dir1", "dir2"):
        if name in field:
            _primvar(surf, name, field[name], "vec3f", UsdGeom.Tokens.vertex, T.Vector3fArray)
    surf.GetPrim().SetDocumentation("design surface z = s(x,y); sigma1/sigma2 in N/m, phi in N*m")
    _bind(surf.GetPrim(), mats["Surface"])
    Usd.ModelAPI(surf.GetPrim()).SetKind(Kind.Tokens.component)


def _add_panels(stage, W, mats, structure: dict, Vl: np.ndarray) -> None:
    """The glass panels (one mesh, double sided) with their planarity as a uniform primvar."""
    from pxr import Kind, Sdf, Usd, UsdGeom

    fv, fo = _faces(structure)
    if len(fo) > 1:
        panels = _define_mesh(stage, W.AppendChild("Panels"), Vl[fv], np.diff(fo), np.arange(len(fv)),
                              double_sided=True)
        if "planarity" in structure:
            _primvar(panels, "planarity", structure["planarity"], "float", UsdGeom.Tokens.uniform,
                     Sdf.ValueTypeNames.FloatArray)
        _bind(panels.GetPrim(), mats["Glass"])
        Usd.ModelAPI(panels.GetPrim()).SetKind(Kind.Tokens.component)


def _faces(structure: dict):
    fv = np.asarray(structure.get("face_vertices", np.zeros(0, np.int64)), np.int64)
    fo = np.asarray(structure.get("face_offsets", np.zeros(1, np.int64)), np.int64)
    return fv, fo


def _add_members(stage, W, mats, tube, frames, data: dict, femf: dict, member_mode: str) -> None:
    """/World/Members: the member count and colour source, the combinations and alpha_cr of the FEM,
    and the tubes (a PointInstancer or one Cylinder prim each) coloured by the sign of the colour force."""
    from pxr import Kind, Sdf, Usd, UsdGeom

    mid, quats, scales = frames
    members = UsdGeom.Xform.Define(stage, W.AppendChild("Members"))
    Usd.ModelAPI(members.GetPrim()).SetKind(Kind.Tokens.component)
    mp = members.GetPrim()
    mp.CreateAttribute("nodegraph:memberCount", Sdf.ValueTypeNames.Int).Set(int(len(data["length"])))
    mp.CreateAttribute("nodegraph:colourForce", Sdf.ValueTypeNames.Token).Set(femf["colour_source"])
    if femf["combination_names"] is not None:
        mp.CreateAttribute("nodegraph:combinationNames", Sdf.ValueTypeNames.StringArray).Set(
            femf["combination_names"])
    if femf["alpha_cr"] is not None:
        mp.CreateAttribute("nodegraph:alphaCr", Sdf.ValueTypeNames.DoubleArray).Set(_vt(femf["alpha_cr"], "double"))
        if femf["alpha_cr_names"] is not None:
            mp.CreateAttribute("nodegraph:alphaCrCombinations", Sdf.ValueTypeNames.StringArray).Set(
                femf["alpha_cr_names"])
    protos = {"Compression": (*tube, "Compression"), "Tension": (*tube, "Tension")}
    sign_index = (femf["colour_force"] >= 0).astype(np.int32)  # 0 compression, 1 tension
    if member_mode == "instancer":
        inst = _define_instancer(stage, members.GetPath().AppendChild("Instancer"), mats, protos, sign_index,
                                 mid, quats, scales)
        _member_primvars(inst, data)
    else:
        _member_prims_sdf(stage.GetRootLayer(), members.GetPath(), mats, data, mid, quats, data["radius"],
                          data["length"])


def _add_supports(stage, W, mats, structure: dict, Vl: np.ndarray, radius: np.ndarray) -> None:
    """Support pyramids (size 6 x the largest member radius) at the supported vertices, with their
    support kind and vertex index."""
    from pxr import Kind, Sdf, Usd, UsdGeom

    sup = np.flatnonzero(np.asarray(structure.get("supported", np.zeros(len(Vl), bool)), bool))
    if not len(sup):
        return
    size = 6.0 * float(radius.max())
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(sup), 1))
    s_inst = _define_instancer(stage, W.AppendChild("Supports"), mats, {"Pyramid": (*_pyramid(), "Support")},
                               np.zeros(len(sup)), Vl[sup], q, np.full((len(sup), 3), size))
    kinds = np.asarray(structure.get("vertex_support", np.full(len(Vl), 2)))[sup]
    _primvar(s_inst, "supportKind", kinds, "int", UsdGeom.Tokens.vertex, Sdf.ValueTypeNames.IntArray)
    _primvar(s_inst, "vertexIndex", sup, "int", UsdGeom.Tokens.vertex, Sdf.ValueTypeNames.IntArray)
    Usd.ModelAPI(s_inst.GetPrim()).SetKind(Kind.Tokens.component)


def _add_deformed_variant(stage, W, mats, tube, vset, u: np.ndarray, Vl, E, radius, fv, fo,
                          deformed_scale: float) -> None:
    """Variant fem=deformed: members and panels on the displaced vertices, |u| at the member midpoints."""
    from pxr import Sdf, UsdGeom

    vset.AddVariant("deformed")
    vset.SetVariantSelection("deformed")
    with vset.GetVariantEditContext():
        dinst = _shape_variant(stage, W, mats, tube, "Deformed", "DeformedPanels", "Deformed",
                               Vl + float(deformed_scale) * u, E, radius, fv, fo,
                               f"FEM displacements magnified {float(deformed_scale):g} times")
        umid = 0.5 * (u[E[:, 0]] + u[E[:, 1]])
        _primvar(dinst, "displacement", np.linalg.norm(umid, axis=1), "double", UsdGeom.Tokens.vertex,
                 Sdf.ValueTypeNames.DoubleArray)
        dinst.GetPrim().CreateAttribute("nodegraph:deformedScale", Sdf.ValueTypeNames.Double).Set(
            float(deformed_scale))


def _add_buckling_variant(stage, W, mats, tube, vset, femf: dict, V, Vl, E, radius, fv, fo,
                          buckling_scale_rel_span: float) -> None:
    """Variant fem=buckling: the first buckling mode (max norm 1) at ``buckling_scale_rel_span`` x the
    span (xy bounding-box diagonal), with its alpha_cr."""
    from pxr import Sdf, UsdGeom

    phi = femf["buckling_mode"]
    span = float(np.linalg.norm(np.ptp(V[:, :2], axis=0)))
    amp = float(buckling_scale_rel_span) * span
    nmax = float(np.linalg.norm(phi, axis=1).max()) if len(phi) else 0.0
    phi1 = phi / nmax if nmax > 0 else phi  # max norm 1 (as the FEMResult contract says), re-normalized
    a_cr = femf["buckling_alpha_cr"]
    vset.AddVariant("buckling")
    vset.SetVariantSelection("buckling")
    with vset.GetVariantEditContext():
        txt = (f"first buckling mode (max norm 1) drawn with amplitude {amp:.4g} m = "
               f"{float(buckling_scale_rel_span):g} x span" + ("" if a_cr is None else f"; alpha_cr {a_cr:.4g}"))
        binst = _shape_variant(stage, W, mats, tube, "BucklingMode", "BucklingPanels", "Buckling", Vl + amp * phi1, E,
                               radius, fv, fo, txt)
        bp = binst.GetPrim()
        pmid = 0.5 * (phi1[E[:, 0]] + phi1[E[:, 1]])
        _primvar(binst, "modeAmplitude", np.linalg.norm(pmid, axis=1), "double", UsdGeom.Tokens.vertex,
                 Sdf.ValueTypeNames.DoubleArray)
        bp.CreateAttribute("nodegraph:bucklingAmplitude", Sdf.ValueTypeNames.Double).Set(amp)
        bp.CreateAttribute("nodegraph:bucklingScaleRelSpan", Sdf.ValueTypeNames.Double).Set(
            float(buckling_scale_rel_span))
        if a_cr is not None:
            bp.CreateAttribute("nodegraph:alphaCr", Sdf.ValueTypeNames.Double).Set(a_cr)
            bp.SetCustomDataByKey("alphaCr", a_cr)


@dataclass(frozen=True)
class SceneOptions:
    """Settings of :func:`build_stage` and the ExportUSD node (its parameters)."""

    filename: str = option("scene.usdc", doc="file name; .usdc/.usd (binary) or .usda (text)")
    member_mode: str = option("instancer", choices=("instancer", "prims"),
                              doc="members as one PointInstancer (fast) or one Cylinder prim each (inspection)")
    deformed_scale: float = option(1.0, unit="1", min=0.0,
                                   doc="magnification of the FEM displacements in the deformed variant")
    buckling_scale_rel_span: float = option(0.05, unit="1", min=0.0,
                                            doc="amplitude of the first buckling mode (max norm 1) in the buckling "
                                                "variant, as a fraction of the span (xy bounding-box diagonal)")
    default_radius: float = option(0.03, unit="m", min=1e-6, doc="member radius when no sizing is given")
    segments: int = option(16, unit="1", min=3, max=128, doc="sides of the unit tube")
    graph_name: str | None = option(None, doc="provenance: graph name")
    graph_hash: str | None = option(None, doc="provenance: graph hash")
    run_time: str | None = option(None, doc="provenance: run time (ISO 8601); 'unknown' if absent")


def build_stage(structure: dict, sizing: dict | None = None, fem: dict | None = None, field: dict | None = None,
                boundary: dict | None = None, opts: SceneOptions = SceneOptions(), provenance: dict | None = None):
    """Build an in-memory ``Usd.Stage`` of the structure (see the module doc for the layout).

    structure, sizing, fem, field, boundary: records of ``nodes/records.py`` (all but structure optional).
    opts: member mode, variant amplitudes, default radius, tube segments (:class:`SceneOptions`).
    provenance: extra ``customLayerData`` entries (graph name/hash, versions, run time).
    """
    member_mode, default_radius = opts.member_mode, opts.default_radius
    if member_mode not in ("instancer", "prims"):
        raise ValueError(f"member_mode must be 'instancer' or 'prims', got {member_mode!r}")
    V = np.asarray(structure["V"], float)
    E = np.asarray(structure["edges"], np.int64)
    m = len(E)
    radius = _member_radius(structure, sizing, default_radius)
    axial = np.asarray(structure.get("axial_force", np.zeros(m)), float)
    femf = fem_member_fields(fem, axial, len(V))
    origin = np.round(0.5 * (V.min(axis=0) + V.max(axis=0)))  # whole metres: float32 points stay local
    Vl = V - origin
    mid, quats, scales, length = member_frames(Vl, E, radius)

    stage, root, mats = _new_stage(origin, provenance, femf)
    W = root.GetPath()
    if boundary is not None:
        _add_boundary(stage, W, mats, boundary, origin, radius)
    if field is not None:
        _add_surface(stage, W, mats, field, origin)
    _add_panels(stage, W, mats, structure, Vl)
    data = {"axial_force": axial, "length": length, "radius": radius,
            "utilization": None if sizing is None else sizing.get("utilization"),
            "section": None if sizing is None else sizing.get("section"),
            "fem_axial_force": femf["fem_axial_force"],
            "fem_utilization": None if fem is None else fem.get("utilization"),
            "colour_force": femf["colour_force"], "governing_force": femf["governing_force"],
            "governing_index": femf["governing_index"], "governing_name": femf["governing_name"]}
    tube = unit_tube(opts.segments)
    _add_members(stage, W, mats, tube, (mid, quats, scales), data, femf, member_mode)
    _add_supports(stage, W, mats, structure, Vl, radius)
    if fem is not None:  # FEM deformed shape and first buckling mode as variants of /World
        u = np.asarray(fem["displacement"], float)
        if u.shape != V.shape:
            raise ValueError(f"FEM displacement has shape {u.shape}, the structure's vertices {V.shape}")
        fv, fo = _faces(structure)
        vset = root.GetPrim().GetVariantSets().AddVariantSet("fem")
        vset.AddVariant("design")
        _add_deformed_variant(stage, W, mats, tube, vset, u, Vl, E, radius, fv, fo, opts.deformed_scale)
        if femf["buckling_mode"] is not None:
            _add_buckling_variant(stage, W, mats, tube, vset, femf, V, Vl, E, radius, fv, fo,
                                  opts.buckling_scale_rel_span)
        vset.SetVariantSelection("design")
    return stage


def stage_bytes(stage, filename: str) -> bytes:
    """Serialize a stage's root layer: text for ``.usda``, crate for ``.usdc``/``.usd``."""
    ext = os.path.splitext(filename)[1].lower()
    if ext == ".usda":
        return stage.GetRootLayer().ExportToString().encode()
    if ext not in (".usdc", ".usd"):
        raise ValueError(f"USD file name must end with .usda, .usdc or .usd, got {filename!r}")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "scene.usdc")
        if not stage.GetRootLayer().Export(path):
            raise RuntimeError("USD crate export failed")
        with open(path, "rb") as fh:
            return fh.read()


# ------------------------------------------------------------------------------------------------
# node
# ------------------------------------------------------------------------------------------------
class ExportUSD(Node):
    type_id = "ExportUSD"
    version = 4
    doc = """Export the structure as a USD stage (Z up, metres): boundary, design surface with principal
    stress primvars, glass panels with planarity, members as tubes sized by their sections (force,
    section, utilization, length, governing combination per member; red tension, blue compression by
    the FEM's axial force of the governing combination, else the FEM's axial force, else Planarize's),
    supports, the FEM deformed shape as the variant fem=deformed of /World and the first buckling mode
    (with its alpha_cr) as fem=buckling."""
    inputs = {
        "structure": Input("Structure", doc="members, panels, supports, axial forces"),
        "sizing": Input("Sizing", doc="sections: member radius = outer_diameter / 2", required=False),
        "fem": Input("FEMResult", doc="member forces (colour), governing combinations, displacements and the first "
                                      "buckling mode for the variants", required=False),
        "field": Input("StressField", doc="design surface and principal stresses", required=False),
        "boundary": Input("Boundary", doc="boundary polygon", required=False),
    }
    outputs = {"usd": Output("File", doc="the USD file (usdc or usda)")}
    options = SceneOptions

    def run(self, ctx, structure, sizing, fem, field, boundary, opts):
        import nodegraph

        filename = opts.filename
        if os.path.basename(filename) != filename or os.path.splitext(filename)[1].lower() not in (
                ".usd", ".usda", ".usdc"):
            raise NodeError(f"filename must be a bare name ending with .usdc, .usda or .usd, got {filename!r}",
                            param="filename")
        prov = {"graphName": opts.graph_name or "unknown", "graphHash": opts.graph_hash or "unknown",
                "nodegraphVersion": nodegraph.__version__, "runTime": opts.run_time or "unknown"}
        try:
            stage = build_stage(structure, sizing, fem, field, boundary, opts, provenance=prov)
        except ValueError as e:
            raise NodeError(str(e)) from None
        data = stage_bytes(stage, filename)
        E = structure["edges"]
        radius = _member_radius(structure, sizing, opts.default_radius)
        metrics = {"members": len(E), "bytes": len(data), "member_mode": opts.member_mode,
                   "radius_min_m": float(radius.min()) if len(E) else 0.0,
                   "radius_max_m": float(radius.max()) if len(E) else 0.0,
                   "panels": int(len(structure.get("face_offsets", [0])) - 1),
                   "has_fem_variant": fem is not None}
        axial = np.asarray(structure.get("axial_force", np.zeros(len(E))), float)
        femf = fem_member_fields(fem, axial, len(structure["V"]))
        metrics["colour_force"] = femf["colour_source"]
        metrics["has_buckling_variant"] = femf["buckling_mode"] is not None
        if femf["buckling_alpha_cr"] is not None:
            metrics["buckling_alpha_cr"] = femf["buckling_alpha_cr"]
        if femf["colour_source"] != "planarize" and len(E):
            # members whose colour (FEM sign) differs from the sign of Planarize's equilibrium force
            differs = (femf["colour_force"] >= 0) != (axial >= 0)
            metrics["sign_differs_from_planarize_fraction"] = float(np.mean(differs))
        return {"usd": {"name": filename, "data": np.frombuffer(data, np.uint8).copy(),
                        "media_type": "model/vnd.usd"}}, metrics
