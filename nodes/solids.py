"""A watertight solid of the structure for a scale model: member tubes unioned with node spheres.

Member e = (a, b) of radius r_e becomes a solid cylinder from V_a to V_b; node v becomes a sphere of
radius R_v = k * max(r_e, e incident to v) (k = ``node_sphere_factor``). The union is computed with
manifold3d (``batch_boolean``), then exported as STL and 3MF in millimetres at the print scale
(1 : ``print_scale``).

Analytic volume of the union (:func:`analytic_union_volume`)::

    V = sum_v 4/3 pi R_v^3 + sum_e pi r_e^2 l_e - sum_e [c(R_a, r_e) + c(R_b, r_e)],
    c(R, r) = integral_0^r 2 pi rho sqrt(R^2 - rho^2) d rho = 2/3 pi (R^3 - (R^2 - r^2)^(3/2)),

c being the part of a half-infinite cylinder of radius r, starting at a sphere's centre, that
lies inside the sphere. It is exact when tubes meet only inside the node spheres (two members at
angle theta overlap up to a distance r / sin(theta/2) from the node, so R_v >= r / sin(theta_min/2)),
spheres do not overlap (l_e >= R_a + R_b) and tubes do not cross other nodes' spheres. The mesh
volume is below it by the polygonization error, which shrinks like 1/segments^2.
"""
from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output
from nodegraph.options import option
from nodes.geometry.frames import member_axes, rot_z_to

__all__ = [
    "SolidsOptions",
    "Solids",
    "analytic_assumptions",
    "analytic_union_volume",
    "export_bytes",
    "node_radii",
    "solid_to_trimesh",
    "structure_solid",
]


def node_radii(nv: int, edges: np.ndarray, radius: np.ndarray, factor: float) -> np.ndarray:
    """R_v = factor * largest radius of the members at v (0 for isolated vertices)."""
    rmax = np.zeros(nv)
    np.maximum.at(rmax, edges[:, 0], radius)
    np.maximum.at(rmax, edges[:, 1], radius)
    return factor * rmax


def analytic_union_volume(V, edges, radius, R_node) -> float:
    """Closed-form volume of tubes union spheres (module doc), m^3."""
    V = np.asarray(V, float)
    L = np.linalg.norm(V[edges[:, 1]] - V[edges[:, 0]], axis=1)
    r = np.asarray(radius, float)

    def cap(R):
        return 2.0 / 3.0 * np.pi * (R**3 - np.clip(R**2 - r**2, 0, None) ** 1.5)

    used = np.zeros(len(V), bool)
    used[edges.ravel()] = True
    spheres = 4.0 / 3.0 * np.pi * np.sum(R_node[used] ** 3)
    return float(spheres + np.sum(np.pi * r**2 * L) - np.sum(cap(R_node[edges[:, 0]]) + cap(R_node[edges[:, 1]])))


def analytic_assumptions(V, edges, radius, R_node) -> dict:
    """Check the conditions under which :func:`analytic_union_volume` is exact.

    Returns the smallest margins: ``sphere_gap`` = min_e l_e - R_a - R_b (m, >= 0 wanted) and
    ``angle_margin`` = min over node pairs of members of R_v sin(theta/2) - max(r_1, r_2) (m, >= 0)."""
    V = np.asarray(V, float)
    E = np.asarray(edges, np.int64)
    L = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    gap = float(np.min(L - R_node[E[:, 0]] - R_node[E[:, 1]])) if len(E) else 0.0
    # incidences (vertex, unit direction away from it, radius), grouped by vertex
    vert = np.r_[E[:, 0], E[:, 1]]
    dirs = np.r_[V[E[:, 1]] - V[E[:, 0]], V[E[:, 0]] - V[E[:, 1]]] / np.r_[L, L][:, None]
    rad = np.r_[radius, radius]
    order = np.argsort(vert, kind="stable")
    vert, dirs, rad = vert[order], dirs[order], rad[order]
    starts = np.r_[0, np.flatnonzero(np.diff(vert)) + 1]
    deg = np.diff(np.r_[starts, len(vert)])
    margin = np.inf
    for d in np.unique(deg[deg >= 2]):  # a few distinct degrees: vectorized per degree
        s = starts[deg == d]
        idx = s[:, None] + np.arange(d)[None, :]  # (nodes, d)
        D, Rr = dirs[idx], rad[idx]
        i, j = np.triu_indices(d, 1)
        cosang = np.clip(np.einsum("nkc,nkc->nk", D[:, i], D[:, j]), -1, 1)
        half = 0.5 * np.arccos(cosang)
        Rv = R_node[vert[s]][:, None]
        margin = min(margin, float(np.min(Rv * np.sin(half) - np.maximum(Rr[:, i], Rr[:, j]))))
    return {"sphere_gap_m": gap, "angle_margin_m": float(margin) if np.isfinite(margin) else 0.0}


def structure_solid(V, edges, radius, *, segments: int = 16, node_sphere_factor: float = 1.5):
    """Union of member cylinders and node spheres with manifold3d. Returns ``(manifold, R_node)``."""
    from manifold3d import Error, Manifold, OpType

    V = np.asarray(V, float)
    E = np.asarray(edges, np.int64)
    r = np.asarray(radius, float)
    if len(E) == 0:
        raise ValueError("the structure has no members")
    a, _b, axis, L = member_axes(V, E)
    R = rot_z_to(axis / L[:, None])
    M = np.concatenate([R * np.c_[r, r, L][:, None, :], a[:, :, None]], axis=2)  # (m,3,4): R diag(r,r,L) | a
    # segments passed by position: manifold3d 3.x calls the argument circular_segments, 4.x quality
    unit_cyl = Manifold.cylinder(1.0, 1.0, 1.0, int(segments))
    parts = [unit_cyl.transform(Mi) for Mi in M]
    Rn = node_radii(len(V), E, r, node_sphere_factor)
    unit_sphere = Manifold.sphere(1.0, int(segments))
    used = np.flatnonzero(Rn > 0)
    for v in used:
        S = np.c_[np.eye(3) * Rn[v], V[v]]
        parts.append(unit_sphere.transform(S))
    U = Manifold.batch_boolean(parts, OpType.Add)
    status = U.status()
    if status != Error.NoError:
        raise RuntimeError(f"manifold union failed: {status}")
    return U, Rn


def solid_to_trimesh(U, scale: float = 1.0):
    """Manifold -> cleaned trimesh (merged vertices, no degenerate faces), scaled by ``scale``."""
    import trimesh

    m = U.to_mesh()
    tm = trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3].astype(float), np.asarray(m.tri_verts), process=False)
    tm.merge_vertices()
    tm.update_faces(tm.nondegenerate_faces())
    tm.remove_unreferenced_vertices()
    if scale != 1.0:
        tm.apply_scale(scale)
    return tm


def _stable_uuids(xml: bytes) -> bytes:
    """Replace the random production-extension UUIDs (trimesh: uuid4) by ones derived from the content."""
    import hashlib
    import re
    import uuid

    pattern = re.compile(rb'UUID="[0-9a-fA-F-]{36}"')
    digest = hashlib.sha256(pattern.sub(b'UUID=""', xml)).hexdigest()
    count = iter(range(1 << 30))
    return pattern.sub(lambda _m: f'UUID="{uuid.uuid5(uuid.NAMESPACE_OID, f"{digest}:{next(count)}")}"'.encode(),
                       xml)


def export_bytes(tm, file_type: str) -> bytes:
    """Serialize a trimesh as binary STL or 3MF (3MF unit: millimetre). Deterministic bytes: the 3MF
    zip is rewritten with fixed entry timestamps, so equal inputs give equal files (the node is pure)."""
    data = tm.export(file_type=file_type)
    if isinstance(data, str):
        data = data.encode()
    data = bytes(data)
    if file_type == "3mf":
        import zipfile

        src = zipfile.ZipFile(io.BytesIO(data))
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                fixed = zipfile.ZipInfo(info.filename, date_time=(1980, 1, 1, 0, 0, 0))
                fixed.compress_type = zipfile.ZIP_DEFLATED
                dst.writestr(fixed, _stable_uuids(src.read(info.filename)))
        data = buf.getvalue()
    return data


@dataclass(frozen=True)
class SolidsOptions:
    """Settings of the Solids node (its parameters)."""

    print_scale: float = option(100.0, unit="1", min=1e-3,
                                doc="model scale 1 : print_scale (100 for 1:100); files are in mm")
    segments: int = option(16, unit="1", min=3, max=256,
                           doc="circular segments of tubes and spheres (volume error ~ 1/segments^2)")
    node_sphere_factor: float = option(1.5, unit="1", min=1.0,
                                       doc="node sphere radius / largest incident member radius (>= sqrt 2 keeps "
                                           "right-angle tube overlaps inside the spheres)")
    default_radius: float = option(0.03, unit="m", min=1e-6, doc="member radius when no sizing is given (full scale)")
    min_printed_diameter: float = option(0.0, unit="mm", min=0.0,
                                         doc="thicken members whose printed diameter would be below this (0: off)")
    basename: str = option("structure", doc="file name stem of the STL and 3MF files")


class Solids(Node):
    type_id = "Solids"
    version = 1
    doc = """Watertight solid of the structure for a scale model: member tubes (outer diameter of the
    section) unioned with node spheres, exported as STL and 3MF in millimetres at 1 : print_scale.
    Reports the solid volume beside the steel volume sum(A l) and the analytic union volume."""
    inputs = {
        "structure": Input("Structure", doc="members and vertices"),
        "sizing": Input("Sizing", doc="sections: tube radius = outer_diameter / 2", required=False),
    }
    outputs = {
        "stl": Output("File", doc="binary STL, mm at print scale"),
        "threemf": Output("File", doc="3MF, mm at print scale"),
    }
    options = SolidsOptions

    def run(self, ctx, structure, sizing, opts):
        basename, print_scale = opts.basename, opts.print_scale
        if "/" in basename or "\\" in basename or not basename:
            raise NodeError(f"basename must be a bare file name stem, got {basename!r}", param="basename")
        V = np.asarray(structure["V"], float)
        E = np.asarray(structure["edges"], np.int64)
        m = len(E)
        L = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
        if sizing is not None:
            r = 0.5 * np.asarray(sizing["outer_diameter"], float)
            A = np.asarray(sizing["area"], float)
            if len(r) != m:
                raise NodeError(f"sizing has {len(r)} members, the structure {m}", input="sizing")
        else:
            r = np.full(m, float(opts.default_radius))
            A = np.pi * r**2  # solid bars of the default radius
        to_mm = 1000.0 / float(print_scale)
        r_min_full = 0.5 * float(opts.min_printed_diameter) / to_mm
        thickened = int(np.sum(r < r_min_full))
        r = np.maximum(r, r_min_full)
        ctx.progress(f"union of {m} tubes and node spheres")
        try:
            U, Rn = structure_solid(V, E, r, segments=opts.segments, node_sphere_factor=opts.node_sphere_factor)
        except ValueError as e:
            raise NodeError(str(e), input="structure") from None
        vol = float(U.volume())
        analytic = analytic_union_volume(V, E, r, Rn)
        assumptions = analytic_assumptions(V, E, r, Rn)
        tm = solid_to_trimesh(U, to_mm)
        stl = export_bytes(tm, "stl")
        threemf = export_bytes(tm, "3mf")
        ext = tm.bounds[1] - tm.bounds[0]
        metrics = {
            "members": m,
            "solid_volume_m3": vol,
            "sum_A_l_m3": float(np.sum(A * L)),
            "analytic_volume_m3": analytic,
            "volume_gap_rel": (vol - analytic) / analytic if analytic > 0 else 0.0,
            "analytic_exact": bool(assumptions["sphere_gap_m"] >= 0 and assumptions["angle_margin_m"] >= 0),
            **assumptions,
            "watertight": bool(tm.is_watertight),
            "genus": int(U.genus()),
            "triangles": len(tm.faces),
            "print_scale": float(print_scale),
            "printed_size_mm": [float(x) for x in ext],
            "min_printed_diameter_mm": float(2 * r.min() * to_mm),
            "members_thickened": thickened,
        }
        return {
            "stl": {"name": f"{basename}.stl", "data": np.frombuffer(stl, np.uint8).copy(), "media_type": "model/stl"},
            "threemf": {"name": f"{basename}.3mf", "data": np.frombuffer(threemf, np.uint8).copy(),
                        "media_type": "model/3mf"},
        }, metrics
