"""Rhino (.3dm, through rhino3dm) and GeoJSON input/output: pure functions, records in, files out.

Writing (:func:`build_3dm`, :func:`file3dm_bytes`): a ``Structure`` with optional ``Sizing``,
``FEMResult``, ``StressField`` and ``Boundary`` (nodes/records.py) becomes a Rhino document in metres:

=====================  ===========================================================================
layer                  objects
=====================  ===========================================================================
Boundary               one closed polyline (user text ``support``: the support kind of every edge,
                       comma separated, edge i = (v_i, v_i+1))
Design surface         one mesh of the design surface, vertex colours by the dominant principal
                       stress (red tension, blue compression, white zero; user text
                       ``stress_scale_n_per_m`` = the |stress| drawn at full colour)
Panels                 one mesh per panel: one planar face (quad or triangle; an n-gon is fanned)
Members::<section>     one line curve per member, one sub-layer per section name (``unsized``
                       without a Sizing); user text on every member, see :data:`MEMBER_KEYS`
Member pipes::<sec.>   (``pipes=True``) one closed tube mesh per member, same user text
Supports               one point per supported vertex (user text ``vertex_id``, ``support``)
Deformed shape         (FEMResult) the members on the displaced vertices, ``deformed_scale`` times
Buckling mode          (FEMResult with ``buckling_mode``) the members on the mode shape
=====================  ===========================================================================

The document's user text (``File3dm.Strings``) carries ``units`` and the provenance passed in
(graph name and hash, node versions as JSON). Model units are metres.

Reading (:func:`read_3dm_boundary`, :func:`read_geojson_boundary`, :func:`read_boundary_source`):
a boundary drawn in Rhino or a GIS becomes exactly the parameters of ``BoundaryInput``
(``polygon``, ``z``, ``support``), see their docstrings.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass

import numpy as np

from nodegraph.options import option

from .records import SUPPORT_KINDS

__all__ = [
    "MEMBER_KEYS",
    "RhinoExportOptions",
    "RhinoIOError",
    "build_3dm",
    "curve_points",
    "file3dm_bytes",
    "member_values",
    "panel_faces",
    "read_3dm_boundary",
    "read_boundary_source",
    "read_geojson_boundary",
    "rhino_mesh",
    "stress_colors",
    "write_3dm_boundary",
]

#: user text keys on every member object (units in the key names)
MEMBER_KEYS = ("member_id", "section", "outer_diameter_mm", "wall_thickness_mm", "length_m", "axial_force_kN",
               "utilization")

#: layer names of :func:`build_3dm`
LAYERS = ("Boundary", "Design surface", "Panels", "Members", "Member pipes", "Supports", "Deformed shape",
          "Buckling mode")

_COLORS = {"Boundary": (20, 20, 20), "Design surface": (180, 180, 175), "Panels": (150, 200, 230),
           "Members": (60, 60, 60), "Member pipes": (90, 90, 90), "Supports": (240, 160, 20),
           "Deformed shape": (30, 160, 60), "Buckling mode": (200, 40, 160)}


class RhinoIOError(ValueError):
    """A file that cannot be read as a boundary; ``field`` names the parameter to blame."""

    def __init__(self, message: str, field: str = "source"):
        super().__init__(message)
        self.field = field


def _rhino():
    try:
        import rhino3dm
    except ImportError:  # pragma: no cover - depends on the installation
        raise RhinoIOError("reading and writing .3dm files needs the rhino3dm package (pip install rhino3dm)") from None
    return rhino3dm


# ------------------------------------------------------------------------------------------------
# writing
# ------------------------------------------------------------------------------------------------
def stress_colors(sigma1: np.ndarray, sigma2: np.ndarray) -> tuple[np.ndarray, float]:
    """Vertex colours (nv,3) uint8 of the dominant principal stress s (the one of larger magnitude, N/m):
    white at 0, pure red at s = +scale (tension), pure blue at s = -scale (compression), linear in between;
    scale = max |s| (1 if all are zero). Returns (colours, scale)."""
    s1, s2 = np.asarray(sigma1, float), np.asarray(sigma2, float)
    s = np.where(np.abs(s1) >= np.abs(s2), s1, s2)
    scale = float(np.max(np.abs(s))) if len(s) else 0.0
    scale = scale if scale > 0 else 1.0
    t = np.clip(s / scale, -1.0, 1.0)
    fade = 255.0 * (1.0 - np.abs(t))  # the two channels that fade towards the pure colour
    red = np.where(t >= 0, 255.0, fade)
    blue = np.where(t >= 0, fade, 255.0)
    return np.rint(np.c_[red, fade, blue]).astype(np.uint8), scale


def member_values(structure: dict, sizing: dict | None = None, fem: dict | None = None) -> dict:
    """Per-member values written as user text (SI arrays; the writer converts to mm and kN).

    axial force: the FEM's governing combination (``axial_force_governing``) if present, else the FEM's
    ``axial_force``, else the structure's (N, tension positive); utilization: the FEM's if present, else
    the sizing's, else absent; ``governing_combination`` names per member when the FEM has them."""
    V = np.asarray(structure["V"], float)
    E = np.asarray(structure["edges"], np.int64)
    m = len(E)
    out = {"length": np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)}
    if fem is not None and fem.get("axial_force_governing") is not None:
        out["axial_force"], out["axial_force_source"] = np.asarray(fem["axial_force_governing"], float), "fem governing"
    elif fem is not None and fem.get("axial_force") is not None:
        out["axial_force"], out["axial_force_source"] = np.asarray(fem["axial_force"], float), "fem"
    else:
        out["axial_force"] = np.asarray(structure.get("axial_force", np.zeros(m)), float)
        out["axial_force_source"] = "structure"
    util = None
    if fem is not None and fem.get("utilization") is not None:
        util = fem["utilization"]
    elif sizing is not None and sizing.get("utilization") is not None:
        util = sizing["utilization"]
    out["utilization"] = None if util is None else np.asarray(util, float)
    if sizing is not None:
        out["section"] = np.asarray(sizing["section"]).astype(str)
        out["outer_diameter"] = np.asarray(sizing["outer_diameter"], float)
        out["wall_thickness"] = np.asarray(sizing["wall_thickness"], float)
    gov = None if fem is None else fem.get("governing_combination")
    if gov is not None:
        names = list(fem.get("combination_names") or [])
        gov = np.asarray(gov, np.int64)
        out["governing_combination"] = np.array([names[k] if 0 <= k < len(names) else str(int(k)) for k in gov])
    for k, v in out.items():
        if isinstance(v, np.ndarray) and len(v) != m:
            raise ValueError(f"{k} has {len(v)} values, the structure {m} members")
    return out


def _layer(model, name: str, parent=None, color=None) -> int:
    rh = _rhino()
    layer = rh.Layer()
    layer.Name = name
    if parent is not None:
        layer.ParentLayerId = model.Layers[parent].Id
    if color is not None:
        layer.Color = (*color, 255)
    return model.Layers.Add(layer)


def _attrs(layer_index: int, name: str | None = None, strings: dict | None = None):
    a = _rhino().ObjectAttributes()
    a.LayerIndex = layer_index
    if name:
        a.Name = name
    for k, v in (strings or {}).items():
        a.SetUserString(str(k), str(v))
    return a


def rhino_mesh(points: np.ndarray, faces, colors: np.ndarray | None = None):
    """A rhino3dm Mesh from (n,3) points (kept in double precision) and faces (lists of 3 or 4 vertex
    indices), with optional (n,3) uint8 vertex colours."""
    rh = _rhino()
    mesh = rh.Mesh()
    for p in np.asarray(points, float):
        mesh.Vertices.AddPoint3d(float(p[0]), float(p[1]), float(p[2]))  # double precision (Add is float32)
    for f in faces:
        mesh.Faces.AddFace(*map(int, f))
    if colors is not None:
        for c in colors:
            mesh.VertexColors.Add(int(c[0]), int(c[1]), int(c[2]))
    mesh.Normals.ComputeNormals()
    return mesh


def panel_faces(k: int):
    """Faces of one k-gon on its own vertices 0..k-1: the face itself for k = 3, 4, else a fan."""
    if k in (3, 4):
        return [list(range(k))]
    return [[0, i, i + 1] for i in range(1, k - 1)]


def _tube(a: np.ndarray, b: np.ndarray, r: float, segments: int):
    """Closed tube (side quads, triangle-fan caps) of radius r from a to b: (points, faces)."""
    d = b - a
    L = float(np.linalg.norm(d))
    w = d / L
    helper = np.array([1.0, 0, 0]) if abs(w[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(w, helper)
    u /= np.linalg.norm(u)
    v = np.cross(w, u)
    t = 2 * np.pi * np.arange(segments) / segments
    ring = r * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
    pts = np.vstack([a + ring, b + ring, a, b])
    s = segments
    i = np.arange(s)
    j = (i + 1) % s
    faces = np.c_[i, j, s + j, s + i].tolist() + np.c_[np.full(s, 2 * s), j, i].tolist() \
        + np.c_[np.full(s, 2 * s + 1), s + i, s + j].tolist()
    return pts, faces


def _fmt(x: float) -> str:
    return f"{float(x):.9g}"


def _new_model(vals: dict, provenance: dict | None):
    """An empty File3dm in metres with the document user text (units, generator, force source,
    provenance)."""
    rh = _rhino()
    model = rh.File3dm()
    model.Settings.ModelUnitSystem = rh.UnitSystem.Meters
    model.Settings.ModelAbsoluteTolerance = 1e-4
    model.Strings["units"] = "model m; user text: lengths m, diameters and thicknesses mm, forces kN (tension +)"
    model.Strings["generator"] = "nodegraph ExportRhino"
    model.Strings["axial_force_source"] = vals["axial_force_source"]
    for k, v in (provenance or {}).items():
        if v is not None:
            model.Strings[str(k)] = v if isinstance(v, str) else json.dumps(v, sort_keys=True)
    return model


def _add_boundary_layer(model, boundary: dict, counts: dict) -> None:
    """Layer "Boundary": the closed polyline, the support kind of every edge as user text."""
    rh = _rhino()
    li = _layer(model, "Boundary", color=_COLORS["Boundary"])
    P = np.c_[np.asarray(boundary["polygon"], float), np.asarray(boundary["z"], float)]
    kinds = ",".join(SUPPORT_KINDS[int(c)] for c in boundary["support"])
    pl = [rh.Point3d(*map(float, p)) for p in np.vstack([P, P[:1]])]
    model.Objects.AddPolyline(pl, _attrs(li, "boundary", {"support": kinds}))
    counts["Boundary"] = 1


def _add_surface_layer(model, field: dict, counts: dict) -> None:
    """Layer "Design surface": one mesh, vertex colours by the dominant principal stress."""
    li = _layer(model, "Design surface", color=_COLORS["Design surface"])
    colors, scale = (stress_colors(field["sigma1"], field["sigma2"]) if "sigma1" in field else (None, None))
    mesh = rhino_mesh(field["V"], np.asarray(field["F"], np.int64).tolist(), colors)
    strings = {} if scale is None else {"stress_scale_n_per_m": _fmt(scale),
                                        "colours": "dominant principal stress: red tension, blue compression"}
    model.Objects.AddMesh(mesh, _attrs(li, "design surface", strings))
    counts["Design surface"] = 1


def _add_panel_layer(model, structure: dict, V: np.ndarray, counts: dict) -> None:
    """Layer "Panels": one mesh per panel with its id, vertices and planarity."""
    fv = np.asarray(structure.get("face_vertices", np.zeros(0, np.int64)), np.int64)
    fo = np.asarray(structure.get("face_offsets", np.zeros(1, np.int64)), np.int64)
    if len(fo) <= 1:
        return
    li = _layer(model, "Panels", color=_COLORS["Panels"])
    plan = structure.get("planarity")
    for f in range(len(fo) - 1):
        ids = fv[fo[f]:fo[f + 1]]
        strings = {"panel_id": f, "vertices": " ".join(map(str, ids.tolist()))}
        if plan is not None:
            strings["planarity"] = _fmt(plan[f])
        model.Objects.AddMesh(rhino_mesh(V[ids], panel_faces(len(ids))), _attrs(li, f"P{f:05d}", strings))
    counts["Panels"] = len(fo) - 1


def _member_strings(vals: dict, E: np.ndarray, section: np.ndarray, i: int) -> dict:
    """The user text of member i (:data:`MEMBER_KEYS`)."""
    strings = {"member_id": i, "section": section[i], "length_m": _fmt(vals["length"][i]),
               "axial_force_kN": _fmt(vals["axial_force"][i] / 1e3), "vertices": f"{E[i, 0]} {E[i, 1]}"}
    if "outer_diameter" in vals:
        strings["outer_diameter_mm"] = _fmt(vals["outer_diameter"][i] * 1e3)
        strings["wall_thickness_mm"] = _fmt(vals["wall_thickness"][i] * 1e3)
    if vals["utilization"] is not None:
        strings["utilization"] = _fmt(vals["utilization"][i])
    if "governing_combination" in vals:
        strings["governing_combination"] = vals["governing_combination"][i]
    return strings


def _add_member_layers(model, V: np.ndarray, E: np.ndarray, vals: dict, pipes: bool, pipe_segments: int,
                       default_radius: float, counts: dict) -> None:
    """Layers "Members::<section>" (one line per member) and, with ``pipes``, "Member pipes::<section>"
    (one tube mesh per member, radius = outer diameter / 2 or ``default_radius`` m)."""
    rh = _rhino()
    m = len(E)
    radius = (0.5 * vals["outer_diameter"]) if "outer_diameter" in vals else np.full(m, float(default_radius))
    section = vals.get("section", np.full(m, "unsized"))
    names = sorted(set(section.tolist()))
    parents = {"Members": _layer(model, "Members", color=_COLORS["Members"])}
    if pipes:
        parents["Member pipes"] = _layer(model, "Member pipes", color=_COLORS["Member pipes"])
    sub = {(p, s): _layer(model, s, parent=parents[p]) for p in parents for s in names}
    for i in range(m):
        strings = _member_strings(vals, E, section, i)
        a, b = V[E[i, 0]], V[E[i, 1]]
        model.Objects.AddLine(rh.Point3d(*map(float, a)), rh.Point3d(*map(float, b)),
                              _attrs(sub[("Members", section[i])], f"M{i:05d}", strings))
        if pipes:
            pts, faces = _tube(a, b, float(radius[i]), int(pipe_segments))
            attrs = _attrs(sub[("Member pipes", section[i])], f"M{i:05d}", strings)
            model.Objects.AddMesh(rhino_mesh(pts, faces), attrs)
    counts["Members"] = m
    if pipes:
        counts["Member pipes"] = m


def _add_support_layer(model, structure: dict, V: np.ndarray, counts: dict) -> None:
    """Layer "Supports": one point per supported vertex with its id and support kind."""
    rh = _rhino()
    sup = np.flatnonzero(np.asarray(structure.get("supported", np.zeros(len(V), bool)), bool))
    if not len(sup):
        return
    li = _layer(model, "Supports", color=_COLORS["Supports"])
    kinds = np.asarray(structure.get("vertex_support", np.full(len(V), 2)))
    for k in sup:
        code = int(kinds[k])
        model.Objects.AddPoint(rh.Point3d(*map(float, V[k])), _attrs(li, f"S{k:05d}", {
            "vertex_id": int(k), "support": SUPPORT_KINDS[code] if 0 <= code < len(SUPPORT_KINDS) else str(code)}))
    counts["Supports"] = len(sup)


def _add_displaced_layer(model, layer: str, V: np.ndarray, E: np.ndarray, U: np.ndarray, scale: float, note: str,
                         counts: dict) -> None:
    """The members on the vertices V + scale U (m) on ``layer``."""
    rh = _rhino()
    li = _layer(model, layer, color=_COLORS[layer])
    Vd = V + scale * U
    for i in range(len(E)):
        model.Objects.AddLine(rh.Point3d(*map(float, Vd[E[i, 0]])), rh.Point3d(*map(float, Vd[E[i, 1]])),
                              _attrs(li, f"M{i:05d}", {"member_id": i, "scale": note}))
    counts[layer] = len(E)


def _add_fem_layers(model, fem: dict, V: np.ndarray, E: np.ndarray, deformed_scale: float, buckling_scale: float,
                    counts: dict) -> None:
    """Layers "Deformed shape" (displacements x ``deformed_scale``) and "Buckling mode" (largest move
    ``buckling_scale`` m), where the FEMResult has them."""
    if fem.get("displacement") is not None:
        U = np.asarray(fem["displacement"], float)
        if U.shape != V.shape:
            raise ValueError(f"FEM displacement has shape {U.shape}, the structure's vertices {V.shape}")
        _add_displaced_layer(model, "Deformed shape", V, E, U, float(deformed_scale),
                             f"displacements x {float(deformed_scale):g}", counts)
    if fem.get("buckling_mode") is not None:
        B = np.asarray(fem["buckling_mode"], float)
        if B.shape != V.shape:
            raise ValueError(f"buckling_mode has shape {B.shape}, the structure's vertices {V.shape}")
        peak = float(np.linalg.norm(B, axis=1).max())
        s = float(buckling_scale) / peak if peak > 0 else 0.0
        _add_displaced_layer(model, "Buckling mode", V, E, B, s,
                             f"mode scaled to a largest move of {float(buckling_scale):g} m", counts)


@dataclass(frozen=True)
class RhinoExportOptions:
    """Settings of :func:`build_3dm` and the ExportRhino node (its parameters)."""

    filename: str = option("structure.3dm", doc="file name, a bare name ending with .3dm")
    pipes: bool = option(False, doc="also write each member as a closed tube mesh (layer Member pipes) with the "
                                    "section's outer diameter")
    pipe_segments: int = option(12, min=3, max=64, unit="1", doc="sides of a pipe mesh")
    default_radius: float = option(0.03, min=1e-6, unit="m", doc="pipe radius when no sizing is given")
    deformed_scale: float = option(1.0, min=0.0, unit="1",
                                   doc="magnification of the FEM displacements on layer Deformed shape")
    buckling_scale: float = option(1.0, min=0.0, unit="m",
                                   doc="largest vertex move of the drawn buckling mode (fem buckling_mode, any "
                                       "normalization, is scaled to it)")
    graph_name: str | None = option(None, doc="provenance: graph name ('unknown' if absent)")
    graph_hash: str | None = option(None, doc="provenance: graph hash ('unknown' if absent; nodegraph run --3dm "
                                              "writes the run's)")


def build_3dm(structure: dict, sizing: dict | None = None, fem: dict | None = None, field: dict | None = None,
              boundary: dict | None = None, opts: RhinoExportOptions = RhinoExportOptions(),
              provenance: dict | None = None):
    """A ``rhino3dm.File3dm`` of the records, in metres (layers and user text in the module doc).

    opts: pipes, scales of the deformed shape and the buckling mode (:class:`RhinoExportOptions`).
    provenance: document user text added as given (e.g. graph_name, graph_hash, node_versions).
    """
    _rhino()  # a clear error without rhino3dm, before anything else
    V = np.asarray(structure["V"], float)
    E = np.asarray(structure["edges"], np.int64)
    vals = member_values(structure, sizing, fem)
    model = _new_model(vals, provenance)
    counts: dict[str, int] = {}
    if boundary is not None:
        _add_boundary_layer(model, boundary, counts)
    if field is not None:
        _add_surface_layer(model, field, counts)
    _add_panel_layer(model, structure, V, counts)
    _add_member_layers(model, V, E, vals, opts.pipes, opts.pipe_segments, opts.default_radius, counts)
    _add_support_layer(model, structure, V, counts)
    if fem is not None:
        _add_fem_layers(model, fem, V, E, opts.deformed_scale, opts.buckling_scale, counts)
    model.Strings["object_counts"] = json.dumps(counts, sort_keys=True)
    return model


def file3dm_bytes(model, version: int = 8) -> bytes:
    """Serialize a File3dm (Rhino ``version`` format) to bytes."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "model.3dm")
        if not model.Write(path, int(version)):
            raise RuntimeError("rhino3dm could not write the .3dm file")
        with open(path, "rb") as fh:
            return fh.read()


def write_3dm_boundary(path, polygon, z=0.0, support=None, *, layer: str = "Boundary", edge_layers: bool = False,
                       units: str = "Meters") -> None:
    """Write a boundary as :func:`read_3dm_boundary` reads it: a closed polyline on ``layer``; the supports
    as the polyline's user text ``support`` (one kind or a comma-separated list) or, with ``edge_layers``,
    as one line per edge on a sub-layer named by its kind. ``units``: a ``rhino3dm.UnitSystem`` name; the
    coordinates are written as given (in those units). Used by tests and scripts/make_rhino_example.py."""
    rh = _rhino()
    P = np.asarray(polygon, float)
    n = len(P)
    zs = np.broadcast_to(np.asarray(z, float), (n,))
    model = rh.File3dm()
    model.Settings.ModelUnitSystem = getattr(rh.UnitSystem, units)
    li = _layer(model, layer)
    pts = [rh.Point3d(float(x), float(y), float(h)) for (x, y), h in zip(P, zs)]
    strings = {}
    kinds = None if support is None else ([support] * n if isinstance(support, str) else list(support))
    if kinds is not None and not edge_layers:
        strings["support"] = kinds[0] if len(set(kinds)) == 1 else ",".join(kinds)
    model.Objects.AddPolyline(pts + pts[:1], _attrs(li, "boundary", strings))
    if kinds is not None and edge_layers:
        sub = {k: _layer(model, k, parent=li) for k in sorted(set(kinds))}
        for i, k in enumerate(kinds):
            model.Objects.AddLine(pts[i], pts[(i + 1) % n], _attrs(sub[k], f"edge {i}"))
    if not model.Write(os.fspath(path), 8):
        raise RuntimeError(f"rhino3dm could not write {path}")


# ------------------------------------------------------------------------------------------------
# reading
# ------------------------------------------------------------------------------------------------
def _kinds_from_text(text: str, n: int, where: str) -> list[str]:
    items = [t.strip() for t in str(text).split(",")]
    if len(items) == 1:
        items = items * n
    if len(items) != n:
        raise RhinoIOError(f"{where}: support lists {len(items)} kinds but the boundary has {n} edges", "source")
    bad = [t for t in items if t not in SUPPORT_KINDS]
    if bad:
        raise RhinoIOError(f"{where}: support kind {bad[0]!r} is not one of {list(SUPPORT_KINDS)}", "source")
    return items


def curve_points(geom) -> np.ndarray | None:
    """Vertices (k,3) of a polyline-like curve (PolylineCurve, LineCurve, NURBS of degree 1), or None."""
    rh = _rhino()
    if isinstance(geom, rh.LineCurve):
        a, b = geom.Line.From, geom.Line.To
        return np.array([[a.X, a.Y, a.Z], [b.X, b.Y, b.Z]])
    if isinstance(geom, rh.PolylineCurve):
        return np.array([[geom.Point(k).X, geom.Point(k).Y, geom.Point(k).Z] for k in range(geom.PointCount)])
    if isinstance(geom, rh.Curve):
        pl = geom.TryGetPolyline()  # a Polyline, or None for a curve that is not one
        if pl is not None:
            return np.array([[pl[k].X, pl[k].Y, pl[k].Z] for k in range(pl.Count)])
    return None


def _read_model(path):
    """The File3dm at ``path`` and the factor from its model units to metres (1 when unitless)."""
    rh = _rhino()
    model = rh.File3dm.Read(os.fspath(path))
    if model is None:
        raise RhinoIOError(f"{os.path.basename(os.fspath(path))} is not a readable .3dm file", "source")
    units = model.Settings.ModelUnitSystem
    unitless = units in (getattr(rh.UnitSystem, "None"), rh.UnitSystem.Unset, rh.UnitSystem.CustomUnits)
    scale = 1.0 if unitless else float(rh.UnitSystem.UnitScale(units, rh.UnitSystem.Meters))
    if not (scale > 0 and math.isfinite(scale)):
        scale = 1.0
    return model, scale


def _boundary_layers(model, layer: str):
    """All layers by index, and the indices of ``layer`` (full path or own name) and its sub-layers."""
    layers = {L.Index: L for L in model.Layers}
    want = {i for i, L in layers.items() if layer in (L.Name, L.FullPath) or
            str(L.FullPath).startswith(f"{layer}::")}
    if not want:
        names = sorted(str(L.FullPath) for L in layers.values())
        raise RhinoIOError(f"no layer {layer!r} in the file (layers: {', '.join(names) or 'none'})", "source_layer")
    return layers, want


def _boundary_and_open_curves(model, want: set, layer: str):
    """The one closed polyline on the layers ``want`` (object, vertices without the closing one) and
    every open polyline-like curve in the file (object, vertices)."""
    loops, others = [], []
    for obj in model.Objects:
        pts = curve_points(obj.Geometry)
        if pts is None:
            continue
        closed = len(pts) >= 4 and np.allclose(pts[0], pts[-1], rtol=0, atol=1e-9 * max(1.0, np.ptp(pts)))
        if closed and obj.Attributes.LayerIndex in want:
            loops.append((obj, pts[:-1]))
        elif not closed:
            others.append((obj, pts))
    if len(loops) != 1:
        raise RhinoIOError(f"layer {layer!r} must hold exactly one closed polyline, found {len(loops)}", "source_layer")
    return loops[0], others


def _boundary_edge_of(pts: np.ndarray, P3: np.ndarray, tol: float) -> int | None:
    """The boundary edge (i, i+1) whose two ends are the curve's ends (within ``tol`` in xy), or None."""
    n = len(P3)
    a, b = pts[0, :2], pts[-1, :2]
    ia = np.flatnonzero(np.linalg.norm(P3[:, :2] - a, axis=1) <= tol)
    ib = np.flatnonzero(np.linalg.norm(P3[:, :2] - b, axis=1) <= tol)
    if len(ia) != 1 or len(ib) != 1:
        return None
    i, j = int(ia[0]), int(ib[0])
    if (i + 1) % n == j:
        return i
    if (j + 1) % n == i:
        return j
    return None


def _curve_support_kind(obj, layers: dict) -> str | None:
    """An edge curve's support kind: its user text ``support``, else its layer's name if that is a kind."""
    kind = obj.Attributes.GetUserString("support")
    if not kind:
        lname = str(layers[obj.Attributes.LayerIndex].Name) if obj.Attributes.LayerIndex in layers else ""
        kind = lname if lname in SUPPORT_KINDS else None
    return kind


def _edge_kinds_from_curves(others: list, P3: np.ndarray, scale: float, layers: dict) -> dict[int, str]:
    """Support kind per boundary edge from the edge curves (rule 1 of :func:`read_3dm_boundary`)."""
    span = float(np.hypot(*np.ptp(P3[:, :2], axis=0))) or 1.0
    tol = 1e-6 * span
    edge_kind: dict[int, str] = {}
    for o, pts in others:
        e = _boundary_edge_of(pts * scale, P3, tol)
        if e is None:
            continue
        kind = _curve_support_kind(o, layers)
        if kind is None:
            continue
        if kind not in SUPPORT_KINDS:
            raise RhinoIOError(f"edge {e}: support kind {kind!r} is not one of {list(SUPPORT_KINDS)}", "source")
        edge_kind[e] = kind
    return edge_kind


def _boundary_supports(edge_kind: dict[int, str], obj, n: int):
    """``support`` of the boundary: from the edge curves (all edges covered), else the polyline's user
    text (one kind or a list), else None."""
    if edge_kind:
        missing = [e for e in range(n) if e not in edge_kind]
        if missing:
            raise RhinoIOError(f"boundary edge {missing[0]} (vertices {missing[0]}-{(missing[0] + 1) % n}) has no "
                               f"support: {len(edge_kind)} of {n} edges have edge curves with a kind", "source")
        return [edge_kind[e] for e in range(n)]
    text = obj.Attributes.GetUserString("support")
    if text:
        kinds = _kinds_from_text(text, n, "the boundary polyline's user text")
        return kinds[0] if len(set(kinds)) == 1 else kinds
    return None


def read_3dm_boundary(path, layer: str = "Boundary") -> dict:
    """The boundary of a Rhino file as BoundaryInput parameters ``{"polygon", "z", "support"}``.

    The boundary is the one closed polyline on layer ``layer`` (its full path ``A::B`` or its own name;
    sub-layers count), in the file's model units, converted to metres. ``z`` is the vertices' Z.
    Per-edge supports, first found wins:

    1. edge curves: lines or polylines (not closed) anywhere in the file whose ends are the two ends of a
       boundary edge (within 1e-6 of the span): the edge's kind is their user text ``support`` or else
       their layer's name when it is a support kind (``fixed``, ``free_z``, ``none``);
    2. the polyline's user text ``support``: one kind, or a comma-separated list, one per edge;
    3. none given: ``support`` is None (BoundaryInput's own ``support`` parameter applies).

    Edges not covered by an edge curve while others are: error (name the edge)."""
    model, scale = _read_model(path)
    layers, want = _boundary_layers(model, layer)
    (obj, P3), others = _boundary_and_open_curves(model, want, layer)
    P3 = P3 * scale
    edge_kind = _edge_kinds_from_curves(others, P3, scale, layers)
    support = _boundary_supports(edge_kind, obj, len(P3))
    return {"polygon": P3[:, :2].tolist(), "z": P3[:, 2].tolist(), "support": support}


def _is_geographic(doc: dict) -> bool:
    crs = json.dumps(doc.get("crs") or {}).upper()
    return any(k in crs for k in ("CRS84", "EPSG::4326", "EPSG:4326", "EPSG::4979"))


def _geojson_document(data) -> dict:
    """The parsed GeoJSON object; geographic coordinates are refused."""
    doc = json.loads(data) if isinstance(data, (str, bytes)) else data
    if not isinstance(doc, dict):
        raise RhinoIOError("a GeoJSON file must hold a JSON object", "source")
    if _is_geographic(doc):
        raise RhinoIOError("GeoJSON coordinates are geographic (degrees); export the polygon in a projected "
                           "CRS in metres", "source")
    return doc


def _geojson_polygon(doc: dict, name: str | None):
    """The one Polygon of the document (the one named ``name`` among several): (geometry, properties)."""
    feats = doc.get("features") if doc.get("type") == "FeatureCollection" else [doc]
    cands = []
    for f in feats or []:
        geom = f.get("geometry") if f.get("type") == "Feature" else f
        if isinstance(geom, dict) and geom.get("type") == "Polygon":
            props = (f.get("properties") or {}) if f.get("type") == "Feature" else {}
            cands.append((geom, props, f.get("id")))
    if name is not None:
        cands = [c for c in cands if c[1].get("name") == name or c[2] == name]
    if len(cands) != 1:
        what = f" named {name!r}" if name is not None else ""
        raise RhinoIOError(f"the GeoJSON must hold exactly one Polygon{what}, found {len(cands)}", "source_layer"
                           if name is not None else "source")
    return cands[0][0], cands[0][1]


def _exterior_ring(geom: dict) -> list[list[float]]:
    """The Polygon's only ring as lists of floats, without a closing vertex equal to the first."""
    rings = geom.get("coordinates") or []
    if len(rings) != 1:
        raise RhinoIOError(f"the Polygon has {max(len(rings) - 1, 0)} hole(s); BoundaryInput takes a simple "
                           "polygon", "source")
    try:
        ring = [list(map(float, c)) for c in rings[0]]
    except (TypeError, ValueError):
        raise RhinoIOError("Polygon coordinates must be lists of numbers", "source") from None
    if len(ring) >= 2 and ring[0] == ring[-1]:
        ring = ring[:-1]
    return ring


def read_geojson_boundary(data, name: str | None = None) -> dict:
    """A GeoJSON Polygon (a geometry, a Feature or a FeatureCollection; text or parsed) as BoundaryInput
    parameters ``{"polygon", "z", "support"}``.

    Coordinates must be projected metres (a ``crs`` naming a geographic system, e.g. EPSG:4326, is refused);
    the exterior ring only (holes are refused); a closing vertex equal to the first is dropped. ``z``: the
    coordinates' third component, else the feature's ``properties.z`` (one number or one per vertex), else
    None. ``support``: ``properties.support``: one kind or a list with one per edge. With several Polygon
    features, ``name`` picks the one whose ``properties.name`` (or ``id``) equals it."""
    geom, props = _geojson_polygon(_geojson_document(data), name)
    ring = _exterior_ring(geom)
    n = len(ring)
    polygon = [c[:2] for c in ring]
    z = [c[2] for c in ring] if n and all(len(c) >= 3 for c in ring) else props.get("z")
    support = props.get("support")
    if isinstance(support, str) and "," in support:
        support = _kinds_from_text(support, n, "properties.support")
    return {"polygon": polygon, "z": z, "support": support}


def read_boundary_source(path, layer: str | None = None) -> dict:
    """Dispatch on the extension: ``.3dm`` -> :func:`read_3dm_boundary` (``layer`` default "Boundary"),
    ``.geojson``/``.json`` -> :func:`read_geojson_boundary` (``layer`` = feature name)."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext == ".3dm":
        return read_3dm_boundary(path, layer or "Boundary")
    if ext in (".geojson", ".json"):
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
            return read_geojson_boundary(text, layer)
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise RhinoIOError(f"{os.path.basename(os.fspath(path))} is not valid GeoJSON: {e}", "source") from None
    raise RhinoIOError(f"source must be a .3dm or .geojson file, got {os.path.basename(os.fspath(path))!r}", "source")


def boundary_params_from_source(source, layer, polygon, z, support):
    """BoundaryInput's ``(polygon, z, support)`` with its ``source`` parameter applied: ``source`` is the
    engine's resolved ``path`` value (``{"path", "file", "sha256"}``) or None. The file's polygon replaces
    ``polygon`` (giving both is an error); its z and supports replace ``z`` and ``support`` where the file
    has them. The file must still have the digest the engine hashed (an edit during the run is an error).
    Raises NodeError naming the parameter."""
    import hashlib

    from nodegraph.errors import NodeError

    if source is None:
        if polygon is None:
            raise NodeError("give the boundary as polygon [[x, y], ...] or as a source file", param="polygon")
        return polygon, z, support
    if polygon is not None:
        raise NodeError("give either polygon or source, not both", param="source")
    path = source["file"]
    with open(path, "rb") as f:
        if hashlib.sha256(f.read()).hexdigest() != source["sha256"]:
            raise NodeError(f"{source['path']} changed while the graph ran; run again", param="source")
    try:
        got = read_boundary_source(path, layer)
    except RhinoIOError as e:
        raise NodeError(f"{source['path']}: {e}", param=e.field) from None
    return (got["polygon"], z if got.get("z") is None else got["z"],
            support if got.get("support") is None else got["support"])
