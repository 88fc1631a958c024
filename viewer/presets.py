"""Presets: how each record type is drawn (colour maps, units, legends).

``plan(bundle)`` returns ``(number_of_columns, draw)`` where ``draw(plotter, pyvista)`` fills the
subplots. The geometry helpers (tubes, polygon faces, crosses) are vectorized numpy and return plain
arrays; pyvista objects are made only in the ``_draw_*`` functions.
"""
from __future__ import annotations

import numpy as np

DIVERGING = "coolwarm"  # blue = compression (negative), red = tension (positive)
SEQUENTIAL = "viridis"
BACKGROUND = "white"
_KNOWN = ("Structure", "Sizing", "FEMResult", "StressField", "CrossField", "PolyMesh", "TriMesh", "Boundary")


# ------------------------------------------------------------------------------------------------
# input normalization
# ------------------------------------------------------------------------------------------------
def as_bundle(value, type_name: str | None) -> dict:
    """``{type name: record}`` from a single record with its type name, or a dict of records."""
    if not isinstance(value, dict):
        raise TypeError(f"expected a record (dict), got {type(value).__name__}")
    keys = set(value)
    if keys and keys <= set(_KNOWN) and all(isinstance(v, dict) for v in value.values()):
        return dict(value)  # a bundle, whatever type name came with it
    if type_name in _KNOWN:
        return {type_name: value}
    guessed = guess_type(value)
    if guessed is None:
        raise ValueError(f"no viewer preset for type {type_name!r}; presets exist for {', '.join(_KNOWN)} "
                         "(or pass a dict of those records keyed by type name)")
    return {guessed: value}


def guess_type(rec: dict) -> str | None:
    """Recognize a record by its fields (for values whose type name is unknown)."""
    k = set(rec)
    if {"V", "edges", "axial_force"} <= k:
        return "Structure"
    if {"V", "F", "sigma1", "sigma2"} <= k:
        return "StressField"
    if {"V", "F", "d1"} <= k:
        return "CrossField"
    if {"V", "face_vertices", "face_offsets"} <= k:
        return "PolyMesh"
    if {"polygon", "z", "support"} <= k:
        return "Boundary"
    if {"V", "F"} <= k:
        return "TriMesh"
    return None


# ------------------------------------------------------------------------------------------------
# geometry helpers (numpy)
# ------------------------------------------------------------------------------------------------
def span_of(V: np.ndarray) -> float:
    V = np.asarray(V, float)
    return float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) or 1.0


def tube_arrays(P0: np.ndarray, P1: np.ndarray, radius: np.ndarray, n_sides: int = 12):
    """Open tubes of given radii between P0[i] and P1[i]: ``(points, faces_flat)`` in VTK cell layout.

    Member i owns points [2 n i, 2 n (i+1)) and cells [n i, n (i+1)) (for per-member cell data)."""
    P0, P1 = np.asarray(P0, float), np.asarray(P1, float)
    m, n = len(P0), int(n_sides)
    a = P1 - P0
    a /= np.maximum(np.linalg.norm(a, axis=1), 1e-300)[:, None]
    helper = np.where((np.abs(a[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    u = np.cross(a, helper)
    u /= np.linalg.norm(u, axis=1)[:, None]
    v = np.cross(a, u)
    t = 2 * np.pi * np.arange(n) / n
    ring = np.cos(t)[None, :, None] * u[:, None, :] + np.sin(t)[None, :, None] * v[:, None, :]  # (m,n,3)
    ring = ring * np.asarray(radius, float)[:, None, None]
    pts = np.concatenate([P0[:, None, :] + ring, P1[:, None, :] + ring], axis=1).reshape(-1, 3)
    base = (2 * n * np.arange(m))[:, None]
    i = np.arange(n)[None, :]
    j = (i + 1) % n
    quads = np.stack([base + i, base + j, base + n + j, base + n + i], axis=-1).reshape(-1, 4)
    faces = np.c_[np.full(len(quads), 4), quads].ravel()
    return pts, faces


def polygon_faces(face_vertices: np.ndarray, face_offsets: np.ndarray) -> np.ndarray:
    """VTK face layout ``[n0, i.., n1, j.., ...]`` from flat face storage (records.PolyMesh)."""
    fv = np.asarray(face_vertices, np.int64)
    fo = np.asarray(face_offsets, np.int64)
    counts = np.diff(fo)
    out = np.empty(len(fv) + len(counts), np.int64)
    starts = fo[:-1] + np.arange(len(counts))  # position of each count in the output
    out[starts] = counts
    mask = np.ones(len(out), bool)
    mask[starts] = False
    out[mask] = fv
    return out


def tri_faces(F: np.ndarray) -> np.ndarray:
    F = np.asarray(F, np.int64)
    return np.c_[np.full(len(F), 3), F].ravel()


def nice_scale(x: float) -> float:
    """Round a positive magnification down to 1, 2 or 5 times a power of ten."""
    if not np.isfinite(x) or x <= 0:
        return 1.0
    e = np.floor(np.log10(x))
    m = x / 10**e
    return float((5 if m >= 5 else 2 if m >= 2 else 1) * 10**e)


def nice_scale_up(x: float) -> float:
    """Round a positive magnification up to 1, 2 or 5 times a power of ten."""
    if not np.isfinite(x) or x <= 0:
        return 1.0
    e = np.floor(np.log10(x))
    m = x / 10**e
    return float((1 if m <= 1 else 2 if m <= 2 else 5 if m <= 5 else 10) * 10**e)


def plan_span(V: np.ndarray) -> float:
    """Diagonal of the xy bounding box (m): the span the buckling-mode amplitude refers to (as in ExportUSD)."""
    V = np.asarray(V, float)
    return float(np.linalg.norm(np.ptp(V[:, :2], axis=0))) or 1.0


def unit_mode(phi: np.ndarray) -> np.ndarray:
    """A mode shape scaled to max vertex norm 1 (the FEMResult contract; re-normalized here)."""
    phi = np.asarray(phi, float)
    n = float(np.linalg.norm(phi, axis=1).max()) if len(phi) else 0.0
    return phi / n if n > 0 else phi


def member_force(bundle) -> tuple[np.ndarray, str]:
    """Axial force per member (N, tension +) for the colours and its source: the FEM's force in each member's
    governing combination, else the FEM's axial force, else the Structure's (Planarize's equilibrium)."""
    s, fem = bundle["Structure"], bundle.get("FEMResult")
    m = len(s["edges"])
    for key, label in (("axial_force_governing", "FEM, governing combination"), ("axial_force", "FEM")):
        if fem is not None and fem.get(key) is not None and np.shape(fem[key]) == (m,):
            return np.asarray(fem[key], float), label
    return np.asarray(s.get("axial_force", np.zeros(m)), float), "Planarize equilibrium"


def auto_deformed_scale(V: np.ndarray, u: np.ndarray, fraction: float = 0.05) -> float:
    """Magnification so that the largest displacement shows as ``fraction`` of the span (>= 1)."""
    umax = float(np.linalg.norm(u, axis=1).max()) if len(u) else 0.0
    if umax <= 0:
        return 1.0
    return max(1.0, nice_scale(fraction * span_of(V) / umax))


def cross_segments(V, F, d1, length):
    """Line segments of the 4-fold cross at each face centroid: ``(points (4 nf, 3), lines_flat)``."""
    V, F, d1 = np.asarray(V, float), np.asarray(F, np.int64), np.asarray(d1, float)
    c = V[F].mean(axis=1)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    d2 = np.cross(n, d1)
    h = 0.5 * np.asarray(length, float)
    h = h[:, None] if np.ndim(h) else h
    pts = np.stack([c - h * d1, c + h * d1, c - h * d2, c + h * d2], axis=1).reshape(-1, 3)
    k = np.arange(2 * len(F))
    lines = np.c_[np.full(len(k), 2), 2 * k, 2 * k + 1].ravel()
    return pts, lines


# ------------------------------------------------------------------------------------------------
# drawing
# ------------------------------------------------------------------------------------------------
def _bar(title: str, **kw) -> dict:
    d = {"title": title, "vertical": False, "position_x": 0.25, "position_y": 0.04, "width": 0.5, "height": 0.06,
         "color": "black", "title_font_size": 16, "label_font_size": 13, "fmt": "%.3g"}
    d.update(kw)
    return d


def _legend(pl, face="triangle"):
    try:  # number of labelled actors in this subplot (pyvista keeps them per renderer)
        n = max(1, len(pl.renderer._labels))
    except AttributeError:  # private pyvista detail changed: a fixed size
        n = 3
    pl.add_legend(bcolor="white", border=True, face=face, loc="lower left", size=(0.28, min(0.06 * n, 0.3)))


def _finish(pl):
    pl.set_background(BACKGROUND)
    pl.view_isometric()
    pl.reset_camera()


def _symmetric(x) -> tuple[float, float]:
    a = float(np.nanmax(np.abs(x))) if np.size(x) else 1.0
    a = a if a > 0 else 1.0
    return -a, a


def _member_radius(bundle, V, m) -> tuple[np.ndarray, str]:
    """Display radii: the sections' outer radii, magnified by a round factor when the largest would be
    thinner than span/300 (real CHS on a 20 m span are a few pixels wide); the factor is reported."""
    sizing = bundle.get("Sizing")
    visible = span_of(V) / 300.0
    if sizing is not None and len(np.asarray(sizing.get("outer_diameter", []))) == m and m:
        r = 0.5 * np.asarray(sizing["outer_diameter"], float)
        k = nice_scale_up(visible / float(r.max())) if r.max() < visible else 1.0
        return r * k, ("radius by section" + (f" (x {k:g} for visibility)" if k > 1 else ""))
    return np.full(m, visible / 1.6), "uniform radius (no sizing)"


def _draw_structure(pl, pv, bundle, col, *, deformed=False, scale=1.0, buckling=False):
    s = bundle["Structure"]
    V = np.asarray(s["V"], float)
    E = np.asarray(s["edges"], np.int64)
    m = len(E)
    r, how = _member_radius(bundle, V, m)
    fem = bundle.get("FEMResult")
    pl.subplot(0, col)
    if buckling:
        phi = unit_mode(fem["buckling_mode"])
        amp = scale * plan_span(V)
        Vb = V + amp * phi
        ghost = pv.PolyData(V, lines=np.c_[np.full(m, 2), E].ravel())
        pl.add_mesh(ghost, color="gray", opacity=0.5, line_width=1, label="undeformed")
        pts, faces = tube_arrays(Vb[E[:, 0]], Vb[E[:, 1]], r)
        tubes = pv.PolyData(pts, faces)
        label = "mode amplitude [1]"
        n_sides = len(pts) // (2 * m) if m else 1
        a = np.linalg.norm(phi, axis=1)
        tubes.point_data[label] = np.repeat(np.c_[a[E[:, 0]], a[E[:, 1]]], n_sides, axis=1).ravel()
        pl.add_mesh(tubes, scalars=label, cmap="plasma", clim=(0.0, 1.0), smooth_shading=True,
                    scalar_bar_args=_bar("buckling mode amplitude [1] (max 1)"))
        a_cr = fem.get("buckling_alpha_cr")
        if a_cr is None and fem.get("alpha_cr") is not None and len(fem["alpha_cr"]):
            a_cr = float(np.min(fem["alpha_cr"]))
        txt = "" if a_cr is None else f", alpha_cr = {float(a_cr):.3g}"
        pl.add_text(f"\n\nfirst buckling mode{txt}\namplitude {amp:.3g} m = {scale:g} x span",
                    position="upper_right", font_size=11, color="black")
    elif deformed:
        u = np.asarray(fem["displacement"], float)
        Vd = V + scale * u
        ghost = pv.PolyData(V, lines=np.c_[np.full(m, 2), E].ravel())
        pl.add_mesh(ghost, color="gray", opacity=0.5, line_width=1, label="undeformed")
        pts, faces = tube_arrays(Vd[E[:, 0]], Vd[E[:, 1]], r)
        tubes = pv.PolyData(pts, faces)
        umag = np.linalg.norm(u, axis=1) * 1e3  # mm
        label = "displacement [mm]"
        n_sides = len(pts) // (2 * m) if m else 1
        # member i owns n_sides points at its start then n_sides at its end (tube_arrays layout)
        tubes.point_data[label] = np.repeat(np.c_[umag[E[:, 0]], umag[E[:, 1]]], n_sides, axis=1).ravel()
        pl.add_mesh(tubes, scalars=label, cmap=SEQUENTIAL, smooth_shading=True,
                    clim=(0.0, max(float(umag.max()) if len(umag) else 0.0, 1e-12)),
                    scalar_bar_args=_bar("displacement magnitude [mm]"))
        umax = float(np.linalg.norm(u, axis=1).max() * 1e3) if len(u) else 0.0
        pl.add_text(f"\n\nFEM deformed shape, displacements x {scale:g}\nmax displacement {umax:.3g} mm",
                    position="upper_right", font_size=11, color="black")
    else:
        pts, faces = tube_arrays(V[E[:, 0]], V[E[:, 1]], r)
        tubes = pv.PolyData(pts, faces)
        N, source = member_force(bundle)
        N = N / 1e3  # kN
        n_sides = len(faces) // (5 * m) if m else 1
        tubes.cell_data["axial force [kN]"] = np.repeat(N, n_sides)
        pl.add_mesh(tubes, scalars="axial force [kN]", cmap=DIVERGING, clim=_symmetric(N), smooth_shading=True,
                    scalar_bar_args=_bar("axial force [kN] (tension +)"))
        fo = np.asarray(s.get("face_offsets", [0]), np.int64)
        if len(fo) > 1:
            panels = pv.PolyData(V, polygon_faces(s["face_vertices"], fo))
            pl.add_mesh(panels, color="lightblue", opacity=0.25, show_edges=False)
        sizing = bundle.get("Sizing")
        note = f"colour: axial force, {source}\n{how}"
        if sizing is not None and "total_mass_kg" in sizing:
            note += f"; steel mass {float(sizing['total_mass_kg']):.4g} kg"
        pl.add_text(f"\n\nmembers: {m}\n{note}", position="upper_right", font_size=11, color="black")
    sup = np.flatnonzero(np.asarray(s.get("supported", np.zeros(len(V), bool)), bool))
    if len(sup):
        size = 12 if len(sup) <= 60 else 7 if len(sup) <= 300 else 4
        pl.add_mesh(pv.PolyData(V[sup]), color="orange", point_size=size, render_points_as_spheres=True)
    _finish(pl)


def _draw_stress(pl, pv, f, col, which):
    V, F = np.asarray(f["V"], float), np.asarray(f["F"], np.int64)
    mesh = pv.PolyData(V, tri_faces(F))
    name = {"sigma1": "sigma1", "sigma2": "sigma2"}[which]
    label = f"{which} [kN/m]"
    mesh.point_data[label] = np.asarray(f[which], float) / 1e3
    both = np.r_[np.asarray(f["sigma1"], float), np.asarray(f["sigma2"], float)] / 1e3
    pl.subplot(0, col)
    pl.add_mesh(mesh, scalars=label, cmap=DIVERGING, clim=_symmetric(both), smooth_shading=True,
                scalar_bar_args=_bar(f"{label} (tension +)"))
    dname = "dir1" if which == "sigma1" else "dir2"
    if dname in f:
        edge = np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1).mean()
        d = np.asarray(f[dname], float) * (0.35 * edge)
        lift = 1e-3 * span_of(V)
        nrm = mesh.compute_normals(point_normals=True, cell_normals=False)["Normals"]
        c = V + lift * nrm
        pts = np.stack([c - d, c + d], axis=1).reshape(-1, 3)
        k = np.arange(len(V))
        pl.add_mesh(pv.PolyData(pts, lines=np.c_[np.full(len(k), 2), 2 * k, 2 * k + 1].ravel()), color="black",
                    line_width=1)
    pl.add_text(f"\n\nprincipal stress {name} and its direction", position="upper_right", font_size=11,
                color="black")
    _finish(pl)


def _draw_cross(pl, pv, c, col):
    V, F = np.asarray(c["V"], float), np.asarray(c["F"], np.int64)
    pl.subplot(0, col)
    pl.add_mesh(pv.PolyData(V, tri_faces(F)), color="whitesmoke", show_edges=True, edge_color="lightgray")
    edge = np.linalg.norm(V[F[:, 1]] - V[F[:, 0]], axis=1)
    pts, lines = cross_segments(V, F, c["d1"], 0.6 * edge)
    pts = pts + 1e-3 * span_of(V) * np.array([0, 0, 1.0])
    pl.add_mesh(pv.PolyData(pts, lines=lines), color="black", line_width=1.5, label="cross field")
    sv = np.asarray(c.get("singular_vertices", []), np.int64)
    si = np.asarray(c.get("singular_index", []), np.int64)
    for sign, colour, label in ((1, "red", "index +1/4 (valence 3)"), (-1, "blue", "index -1/4 (valence 5)")):
        sel = sv[si == sign] if len(sv) else sv
        if len(sel):
            pl.add_mesh(pv.PolyData(V[sel]), color=colour, point_size=18, render_points_as_spheres=True,
                        label=label)
    other = sv[np.abs(si) > 1] if len(sv) else sv
    if len(other):
        pl.add_mesh(pv.PolyData(V[other]), color="magenta", point_size=18, render_points_as_spheres=True,
                    label="|index| > 1/4")
    _legend(pl, face="circle")
    pl.add_text(f"\n\ncross field, {len(sv)} singularities", position="upper_right", font_size=11, color="black")
    _finish(pl)


def _draw_polymesh(pl, pv, p, col):
    V = np.asarray(p["V"], float)
    mesh = pv.PolyData(V, polygon_faces(p["face_vertices"], p["face_offsets"]))
    pl.subplot(0, col)
    nf = len(p["face_offsets"]) - 1
    if "planarity" in p and len(p["planarity"]) == nf:
        mesh.cell_data["planarity"] = np.asarray(p["planarity"], float)
        pl.add_mesh(mesh, scalars="planarity", cmap=SEQUENTIAL, show_edges=True, edge_color="black",
                    scalar_bar_args=_bar("planarity [1] (diagonal distance / mean edge)", fmt="%.2e"))
        pl.add_text(f"\n\n{nf} faces, max planarity {float(np.max(p['planarity'])):.3g}", position="upper_right",
                    font_size=11, color="black")
    else:
        pl.add_mesh(mesh, color="lightgray", show_edges=True)
    _finish(pl)


SUPPORT_STYLE = {-1: ("inside", "lightgray"), 0: ("no support", "royalblue"), 1: ("supported, z free", "orange"),
                 2: ("fixed", "darkred")}


def _draw_trimesh(pl, pv, t, col):
    V, F = np.asarray(t["V"], float), np.asarray(t["F"], np.int64)
    pl.subplot(0, col)
    pl.add_mesh(pv.PolyData(V, tri_faces(F)), color="whitesmoke", show_edges=True, edge_color="gray")
    if "vertex_support" in t:
        code = np.asarray(t["vertex_support"])
        for k, (label, colour) in SUPPORT_STYLE.items():
            if k >= 0 and np.any(code == k):
                pl.add_mesh(pv.PolyData(V[code == k]), color=colour, point_size=9, render_points_as_spheres=True,
                            label=label)
        _legend(pl, face="circle")
    pl.add_text(f"\n\n{len(V)} vertices, {len(F)} triangles", position="upper_right", font_size=11, color="black")
    _finish(pl)


def _draw_boundary(pl, pv, b, col, alone=True):
    P = np.c_[np.asarray(b["polygon"], float), np.asarray(b["z"], float)]
    n = len(P)
    pl.subplot(0, col)
    i = np.arange(n)
    if alone:
        code = np.asarray(b["support"])
        for k, (label, colour) in SUPPORT_STYLE.items():
            sel = i[code == k]
            if k >= 0 and len(sel):
                seg = np.c_[np.full(len(sel), 2), sel, (sel + 1) % n].ravel()
                pl.add_mesh(pv.PolyData(P, lines=seg), color=colour, line_width=6, label=f"edge: {label}")
        pl.add_mesh(pv.PolyData(P), color="black", point_size=10, render_points_as_spheres=True)
        if b.get("has_forces"):
            Fv = np.c_[np.asarray(b["forces"], float), np.zeros(n)]
            fmax = float(np.linalg.norm(Fv, axis=1).max())
            if fmax > 0:
                arrows = pv.PolyData(P)
                arrows["force"] = Fv * (0.15 * span_of(P) / fmax)
                pl.add_mesh(arrows.glyph(orient="force", scale=False, factor=0.15 * span_of(P)), color="green",
                            label=f"boundary forces (max {fmax / 1e3:.3g} kN)")
        _legend(pl)
        pl.add_text(f"\n\nboundary: {n} vertices", position="upper_right", font_size=11, color="black")
        _finish(pl)
    else:
        seg = np.c_[np.full(n, 2), i, (i + 1) % n].ravel()
        pl.add_mesh(pv.PolyData(P, lines=seg), color="black", line_width=3)


#: default amplitude of the buckling mode, as a fraction of the span (ExportUSD's buckling_scale_rel_span)
BUCKLING_SCALE = 0.05


def plan(bundle: dict, deformed_scale: float | None = None, buckling_scale: float | None = None,
         buckling: str = "auto"):
    """Choose the subplots for a bundle of records: ``(ncols, draw(pl, pv))``.

    A Structure with a FEMResult shows the members coloured by the FEM's axial force (governing
    combination where given) and the deformed shape; when the FEMResult has a ``buckling_mode``, a third
    subplot shows it with amplitude ``buckling_scale`` x span (xy bounding-box diagonal; default
    :data:`BUCKLING_SCALE`). ``buckling``: "auto" (that third subplot when there is a mode), "only"
    (the buckling mode alone), "off"."""
    if buckling not in ("auto", "only", "off"):
        raise ValueError(f"buckling must be 'auto', 'only' or 'off', got {buckling!r}")
    if "Structure" in bundle:
        fem = bundle.get("FEMResult")
        if fem is not None:
            V = np.asarray(bundle["Structure"]["V"], float)
            u = np.asarray(fem["displacement"], float)
            if u.shape != V.shape:
                raise ValueError(f"FEMResult displacement {u.shape} does not match the structure's vertices {V.shape}")
            k = float(deformed_scale) if deformed_scale is not None else auto_deformed_scale(V, u)
            has_mode = fem.get("buckling_mode") is not None
            if has_mode and np.shape(fem["buckling_mode"]) != V.shape:
                raise ValueError(f"FEMResult buckling_mode {np.shape(fem['buckling_mode'])} does not match the "
                                 f"structure's vertices {V.shape}")
            if buckling == "only" and not has_mode:
                raise ValueError("the FEMResult has no buckling_mode (FEMCheck without a buckling analysis)")
            b = float(buckling_scale) if buckling_scale is not None else BUCKLING_SCALE
            panels = []
            if buckling != "only":
                panels += [dict(), dict(deformed=True, scale=k)]
            if has_mode and buckling != "off":
                panels.append(dict(buckling=True, scale=b))

            def draw(pl, pv):
                for c, kw in enumerate(panels):
                    _draw_structure(pl, pv, bundle, c, **kw)
                    if "Boundary" in bundle:
                        _draw_boundary(pl, pv, bundle["Boundary"], c, alone=False)
                if len(panels) > 1:
                    pl.link_views()
            return len(panels), draw

        def draw(pl, pv):
            _draw_structure(pl, pv, bundle, 0)
            if "Boundary" in bundle:
                _draw_boundary(pl, pv, bundle["Boundary"], 0, alone=False)
        return 1, draw
    for t in ("Sizing", "FEMResult"):
        if t in bundle and len(bundle) == 1:
            raise ValueError(f"a {t} is shown on its Structure: pass {{'Structure': s, '{t}': x}} "
                             f"(nodegraph view: select the node producing the Structure too)")
    if "StressField" in bundle:
        f = bundle["StressField"]

        def draw(pl, pv):
            _draw_stress(pl, pv, f, 0, "sigma1")
            _draw_stress(pl, pv, f, 1, "sigma2")
            pl.link_views()
        return 2, draw
    for t, fn in (("CrossField", _draw_cross), ("PolyMesh", _draw_polymesh), ("TriMesh", _draw_trimesh),
                  ("Boundary", _draw_boundary)):
        if t in bundle:
            rec = bundle[t]
            return 1, (lambda pl, pv, fn=fn, rec=rec: fn(pl, pv, rec, 0))
    raise ValueError(f"nothing to show in a bundle of {sorted(bundle)}")
