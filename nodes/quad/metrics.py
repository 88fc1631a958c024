"""Pure measurements of a PolyMesh (V, face_vertices, face_offsets): corner angles on the surface,
planarity (paper Fig. 6: distance between the diagonals over the mean edge length), valence,
flipped / degenerate faces, misalignment of the edges against a per-face cross field.
"""
from __future__ import annotations

import igl
import numpy as np

__all__ = [
    "corner_angles",
    "degenerate_faces",
    "edge_misalignment",
    "face_edges",
    "face_index",
    "face_sizes",
    "flipped_faces",
    "interior_faces",
    "planarity",
    "signed_areas_xy",
    "summary",
    "unique_edges",
    "valence",
]


def _stat(fn, x) -> float:
    """fn(x) as a float, NaN for an empty selection."""
    return float(fn(x)) if len(x) else float("nan")


def face_sizes(fo):
    return np.diff(fo)


def face_index(fo):
    """Face id of every entry of face_vertices."""
    return np.repeat(np.arange(len(fo) - 1), np.diff(fo))


def _next(fo):
    n = fo[-1]
    nxt = np.arange(n) + 1
    nxt[fo[1:] - 1] = fo[:-1]
    return nxt


def _prev(fo):
    prv = np.arange(fo[-1]) - 1
    prv[fo[:-1]] = fo[1:] - 1
    return prv


def face_edges(fv, fo):
    """Directed half-edges (k,2), one per face corner: corner -> next corner."""
    return np.c_[fv, fv[_next(fo)]]


def unique_edges(fv, fo):
    """Undirected edges (m,2) and the number of faces using each (1: boundary, 2: interior)."""
    E = np.sort(face_edges(fv, fo), axis=1)
    U, cnt = np.unique(E, axis=0, return_counts=True)
    return U, cnt


def corner_angles(V, fv, fo):
    """Angle (deg) at every face corner, measured in 3D (on the lifted surface)."""
    p = V[fv]
    a = V[fv[_prev(fo)]] - p
    b = V[fv[_next(fo)]] - p
    c = np.sum(a * b, 1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def planarity(V, fv, fo):
    """Per face: distance between the two diagonal lines / mean edge length (quads; 0 otherwise)."""
    nf = len(fo) - 1
    out = np.zeros(nf)
    q = np.nonzero(np.diff(fo) == 4)[0]
    if len(q) == 0:
        return out
    idx = fo[q][:, None] + np.arange(4)
    P = V[fv[idx]]  # (nq,4,3)
    d1 = P[:, 2] - P[:, 0]
    d2 = P[:, 3] - P[:, 1]
    n = np.cross(d1, d2)
    nn = np.linalg.norm(n, axis=1)
    dist = np.abs(np.sum((P[:, 1] - P[:, 0]) * n, 1)) / np.maximum(nn, 1e-300)
    el = np.linalg.norm(P - np.roll(P, -1, axis=1), axis=2).mean(axis=1)
    out[q] = dist / el
    return out


def valence(nv, fv, fo):
    U, _ = unique_edges(fv, fo)
    return np.bincount(U.ravel(), minlength=nv)


def signed_areas_xy(V, fv, fo):
    """Shoelace area of each face in the xy-plane (positive: counter-clockwise seen from +z)."""
    x, y = V[fv, 0], V[fv, 1]
    nx = _next(fo)
    return np.bincount(face_index(fo), 0.5 * (x * y[nx] - x[nx] * y), len(fo) - 1)


def flipped_faces(V, fv, fo):
    """Faces whose xy area is not positive, or with a reflex-turning corner sequence that
    self-overlaps (any corner whose turn sign disagrees while the face is a quad)."""
    A = signed_areas_xy(V, fv, fo)
    flipped = A <= 0
    # quads must be convex-ish: every corner turns left
    p = V[fv, :2]
    a = p - V[fv[_prev(fo)], :2]
    b = V[fv[_next(fo)], :2] - p
    turn = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    quad = np.diff(fo) == 4
    bad_turn = np.bincount(face_index(fo), turn <= 0, len(fo) - 1) > 0
    return flipped | (quad & bad_turn)


def degenerate_faces(V, fv, fo, edge_length, min_angle_deg=5.0, min_area_fraction=0.01):
    """Faces with a corner angle < min_angle_deg (or > 180 - min_angle_deg) or area below
    min_area_fraction * edge_length^2."""
    ang = corner_angles(V, fv, fo)
    fi = face_index(fo)
    bad = np.bincount(fi, (ang < min_angle_deg) | (ang > 180 - min_angle_deg), len(fo) - 1) > 0
    return bad | (np.abs(signed_areas_xy(V, fv, fo)) < min_area_fraction * edge_length ** 2)


def interior_faces(fv, fo, boundary_vertex):
    """Faces none of whose vertices lies on the boundary."""
    return np.bincount(face_index(fo), boundary_vertex[fv], len(fo) - 1) == 0


def edge_misalignment(V, edges, field_V, field_F, d1, d2=None):
    """Angle (deg) between each edge chord and the nearest arm of the cross of the field face under
    the edge midpoint (located in the xy-plane): min over the arms of acos |e . d| / |e|."""
    P = V[edges]
    mid = P.mean(axis=1)
    e = P[:, 1] - P[:, 0]
    tree = igl.AABB()
    V2 = np.ascontiguousarray(np.c_[field_V[:, :2], np.zeros(len(field_V))], float)  # igl.AABB is 3D
    Fi = np.ascontiguousarray(field_F, np.int64)
    tree.init(V2, Fi)
    _, fi, _ = tree.squared_distance(V2, Fi, np.ascontiguousarray(np.c_[mid[:, :2], np.zeros(len(mid))]))
    fi = np.asarray(fi).ravel()
    a = d1[fi]
    if d2 is None:
        _, _, N = igl.local_basis(np.ascontiguousarray(field_V, float), Fi)
        b = np.cross(N[fi], a)
    else:
        b = d2[fi]
    en = np.linalg.norm(e, axis=1)
    # project the chord on the face's tangent plane
    nrm = np.cross(a, b)
    et = e - np.sum(e * nrm, 1)[:, None] * nrm
    etn = np.linalg.norm(et, axis=1)
    ca = np.abs(np.sum(et * a, 1)) / np.maximum(etn, 1e-300)
    cb = np.abs(np.sum(et * b, 1)) / np.maximum(etn, 1e-300)
    del en
    return np.degrees(np.arccos(np.clip(np.maximum(ca, cb), -1, 1)))


def summary(mesh: dict, edge_length: float | None = None, field: dict | None = None,
            singular_positions=None) -> dict:
    """Quality metrics of a PolyMesh record (see docs/quad.md)."""
    V, fv, fo = mesh["V"], mesh["face_vertices"], mesh["face_offsets"]
    bv = np.asarray(mesh["boundary_vertex"], bool)
    sizes = np.diff(fo)
    inter = interior_faces(fv, fo, bv)
    quad = sizes == 4
    ang = corner_angles(V, fv, fo)
    fi = face_index(fo)
    corner_all = (inter & quad)[fi]
    # corners at the field singularities (valence 3: 120 deg, valence 5: 72 deg) are excluded from the
    # headline figure; mean_corner_deviation_all_deg keeps them
    sing = np.asarray(mesh.get("singular", np.zeros(len(V), bool)), bool)
    corner_int_quad = corner_all & ~sing[fv]
    U, cnt = unique_edges(fv, fo)
    el = np.linalg.norm(V[U[:, 1]] - V[U[:, 0]], axis=1)
    val = np.bincount(U.ravel(), minlength=len(V))
    pl = planarity(V, fv, fo)
    out = {
        "n_vertices": len(V), "n_faces": len(sizes),
        "n_interior_faces": int(inter.sum()),
        "interior_quad_fraction": float(quad[inter].mean()) if inter.any() else float("nan"),
        "quad_fraction": float(quad.mean()),
        "n_flipped": int(flipped_faces(V, fv, fo).sum()),
        "mean_corner_deviation_deg": _stat(np.mean, np.abs(ang[corner_int_quad] - 90)),
        "p95_corner_deviation_deg": _stat(lambda x: np.percentile(x, 95), np.abs(ang[corner_int_quad] - 90)),
        "mean_corner_deviation_all_deg": _stat(np.mean, np.abs(ang[corner_all] - 90)),
        "median_edge_length": float(np.median(el)),
        "planarity_max": float(pl[quad & inter].max()) if (quad & inter).any() else 0.0,
        "planarity_mean": float(pl[quad & inter].mean()) if (quad & inter).any() else 0.0,
    }
    interior_v = ~bv
    irregular = interior_v & (val != 4)
    out["n_irregular_interior_vertices"] = int(irregular.sum())
    if edge_length is not None:
        out["n_degenerate"] = int(degenerate_faces(V, fv, fo, edge_length).sum())
        out["median_edge_length_over_target"] = out["median_edge_length"] / edge_length
        if singular_positions is not None and len(singular_positions):
            from scipy.spatial import cKDTree
            d, _ = cKDTree(np.asarray(singular_positions)[:, :2]).query(V[irregular, :2])
            out["n_irregular_away_from_singularities"] = int((d > 1.5 * edge_length).sum())
        else:
            out["n_irregular_away_from_singularities"] = int(irregular.sum())
    if field is not None:
        # headline: edges with no boundary vertex (like the interior faces); *_all: every edge not on the boundary
        e_all = (cnt == 2) & ~(bv[U[:, 0]] & bv[U[:, 1]])
        mis_all = edge_misalignment(V, U[e_all], field["V"], field["F"], field["d1"], field.get("d2"))
        inner = ~(bv[U[e_all, 0]] | bv[U[e_all, 1]])
        mis = mis_all[inner]
        out["mean_misalignment_deg"] = float(mis.mean()) if len(mis) else float("nan")
        out["p95_misalignment_deg"] = float(np.percentile(mis, 95)) if len(mis) else float("nan")
        out["mean_misalignment_all_deg"] = float(mis_all.mean()) if len(mis_all) else float("nan")
    return out
