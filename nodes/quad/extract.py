"""Quad mesh extraction from the integer isolines of a seamless parametrization (paper section 3.3
step 2). The surface is a graph over the plane, so the net is assembled in the xy-plane:

1. ``igl.isolines`` of u and of v at every integer on the cut mesh (corner xy positions);
   the seam transitions map integer isolines onto integer isolines, so no seam tracing is needed;
   segment endpoints are welded with a KD-tree (tolerance ``1e-6 edge_length``) and free ends are
   pushed slightly outward so that they cross the boundary polygon;
2. shapely: union of the segments and the exact boundary ring (noding), ``polygonize``;
3. corners = noded-graph nodes of degree >= 3 plus the polygon corners; a face with 4 corners is
   a quad; boundary cells smaller than ``min_cell_area * edge_length^2`` (or thinner than
   ``0.15 edge_length``) are merged into the neighbour sharing the longest border;
4. vertices welded, lifted with z = s(x, y) by barycentric interpolation on the input triangles.
"""
from __future__ import annotations

import igl
import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import LinearRing, Polygon

from nodes.records import SUPPORT_NONE

__all__ = [
    "cells_to_polymesh",
    "extract_quad_mesh",
    "isoline_segments",
    "lift_to_surface",
    "merge_small_boundary_cells",
    "polygonize_cells",
    "restore_polygon_corners",
]


def isoline_segments(XYc, Fc, uv):
    """All integer isolines of u and v as segments (m,2,2) in the plane."""
    XYc = np.ascontiguousarray(XYc[:, :2], float)
    segs = []
    for c in range(2):
        S = np.ascontiguousarray(uv[:, c])
        vals = np.arange(np.ceil(S.min()), np.floor(S.max()) + 1, dtype=float)
        if len(vals) == 0:
            continue
        iV, iE, _ = igl.isolines(XYc, Fc, S, vals)
        if len(iE):
            segs.append(iV[iE][:, :, :2])
    if not segs:
        return np.zeros((0, 2, 2))
    return np.concatenate(segs)


def _weld_points(P, tol):
    """Representative index per point, merging points closer than tol (union-find over pairs)."""
    tree = cKDTree(P)
    pairs = tree.query_pairs(tol, output_type="ndarray")
    parent = np.arange(len(P))
    if len(pairs):
        import scipy.sparse as sp
        from scipy.sparse.csgraph import connected_components
        A = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(P), len(P)))
        _, parent = connected_components(A, directed=False)
    return parent


def polygonize_cells(segs, polygon, edge_length):
    """Faces of the arrangement of the isoline segments and the boundary polygon (shapely polygons)."""
    tol = 1e-6 * edge_length
    P = segs.reshape(-1, 2)
    lab = _weld_points(P, tol)
    # representative coordinates: the first point of each cluster
    _, first = np.unique(lab, return_index=True)
    rep = P[first][np.searchsorted(np.unique(lab), lab)]
    S = rep.reshape(-1, 2, 2)
    keep = np.linalg.norm(S[:, 1] - S[:, 0], axis=1) > tol
    S = S[keep]
    lab2 = lab.reshape(-1, 2)[keep]
    deg = np.bincount(lab2.ravel(), minlength=lab.max() + 1)
    # push free ends outward by 1e-3 edge_length (they end on the boundary polygon)
    for e in range(2):
        free = deg[lab2[:, e]] == 1
        d = S[free, e] - S[free, 1 - e]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        S[free, e] += 1e-3 * edge_length * d
    lines = shapely.linestrings(S.reshape(-1, 2), indices=np.repeat(np.arange(len(S)), 2))
    ring = LinearRing(polygon)
    noded = shapely.unary_union(np.r_[lines, [ring]])
    polys = shapely.get_parts(shapely.polygonize(shapely.get_parts(noded)))
    dom = Polygon(polygon)
    inside = shapely.contains(dom.buffer(1e-9 * edge_length), shapely.point_on_surface(polys))
    return polys[inside]


def merge_small_boundary_cells(polys, polygon, edge_length, min_cell_area=0.25, min_width=0.15):
    """Merge boundary cells of area < min_cell_area l^2 or width (2 area / perimeter) < min_width l
    into the neighbour sharing the longest border. Returns the new list and the number merged."""
    polys = list(polys)
    ring = LinearRing(polygon)
    l2 = edge_length * edge_length
    n_merged = 0
    for _ in range(3 * len(polys)):
        arr = np.array(polys, dtype=object)
        area = shapely.area(arr)
        per = shapely.length(arr)
        touches = shapely.distance(arr, ring) < 1e-7 * edge_length
        small = touches & ((area < min_cell_area * l2) | (2 * area / per < min_width * edge_length))
        if not small.any():
            break
        i = int(np.nonzero(small)[0][np.argmin(area[small])])
        tree = shapely.STRtree(arr)
        nb = tree.query(arr[i], predicate="intersects")
        nb = nb[nb != i]
        if len(nb) == 0:
            break
        shared = np.array([shapely.intersection(arr[i].boundary, arr[k].boundary).length for k in nb])
        if shared.max() <= 0:
            break
        k = int(nb[np.argmax(shared)])
        try:
            merged = shapely.union(arr[i], arr[k])
        except shapely.errors.GEOSException:
            # nearly coincident vertices of the two cells: union them on a fine precision grid
            try:
                merged = shapely.union(arr[i], arr[k], grid_size=1e-9 * edge_length)
            except shapely.errors.GEOSException:
                break
        if merged.geom_type != "Polygon":
            break
        merged = shapely.Polygon(merged.exterior)
        polys[k] = merged
        polys.pop(i)
        n_merged += 1
    return polys, n_merged


def cells_to_polymesh(polys, polygon, edge_length):
    """Shapely cells -> (XY (nv,2), face corner lists (flat, offsets)), corners = nodes of degree >= 3
    plus the polygon corners, faces counter-clockwise."""
    ext = shapely.get_exterior_ring(shapely.orient_polygons(np.asarray(polys, dtype=object)))
    coords, gi = shapely.get_coordinates(ext, return_index=True)
    last = np.r_[gi[1:] != gi[:-1], True]  # closing coordinate of each ring
    allc, gi = coords[~last], gi[~last]
    sizes = np.bincount(gi, minlength=len(ext))
    key, inv = np.unique(allc, axis=0, return_inverse=True)
    inv = inv.ravel()
    off = np.r_[0, np.cumsum(sizes)]
    nxt = np.arange(len(allc)) + 1
    nxt[off[1:] - 1] = off[:-1]
    E = np.sort(np.c_[inv, inv[nxt]], axis=1)
    E = np.unique(E[E[:, 0] != E[:, 1]], axis=0)
    deg = np.bincount(E.ravel(), minlength=len(key))
    corner = deg >= 3
    _, pc = cKDTree(key).query(np.asarray(polygon, float))
    corner[pc] = True
    is_c = corner[inv]
    nc = np.bincount(gi[is_c], minlength=len(ext))
    keep_face = nc >= 3
    sel = is_c & keep_face[gi]
    fvc = inv[sel]
    fo = np.r_[0, np.cumsum(nc[keep_face])]
    used = np.unique(fvc)
    remap = -np.ones(len(key), np.int64)
    remap[used] = np.arange(len(used))
    face_vertices = remap[fvc]
    pcorner = -np.ones(len(used), np.int64)
    ok = remap[pc] >= 0
    pcorner[remap[pc][ok]] = np.nonzero(ok)[0]
    return key[used], face_vertices.astype(np.int64), np.asarray(fo, np.int64), pcorner


def restore_polygon_corners(XY, fv, fo, polygon, edge_length):
    """Put every polygon corner back into the boundary faces whose boundary edge cuts across it.

    Collapsing or merging boundary cells can leave a mesh boundary edge (u, v), u and v on the
    polygon, that spans a polygon corner: the corner is then no vertex of the mesh (a nearly straight
    corner of 175 deg is the typical case), a load at the corner has no vertex to sit on, and at a
    re-entrant corner the edge leaves the domain. For each such edge the polygon corners on the ring
    arc from u to v (counter-clockwise faces on a counter-clockwise polygon run along the ring in its
    direction) are inserted between u and v, at their exact coordinates. Returns (XY, fv, fo, pcorner
    (nv,) polygon vertex per mesh vertex or -1, n_inserted)."""
    P = np.asarray(polygon, float)
    n = len(P)
    ring = LinearRing(P)
    per = float(ring.length)
    tol = 1e-7 * edge_length
    XY = np.asarray(XY, float)
    # exact polygon corners among the vertices (welded within tol)
    dc, jc = cKDTree(XY).query(P) if len(XY) else (np.full(n, np.inf), np.zeros(n, np.int64))
    used = np.zeros(len(XY), bool)
    used[fv] = True
    cid = np.where((dc < 10 * tol) & used[jc], jc, -1)
    XY = XY.copy()
    XY[cid[cid >= 0]] = P[cid >= 0]
    # arc position of every vertex on the ring (nan off the ring) and of the corners
    on = shapely.distance(shapely.points(XY), ring) < tol
    s = np.full(len(XY), np.nan)
    s[on] = shapely.line_locate_point(ring, shapely.points(XY[on]))
    s_corner = np.r_[0.0, np.cumsum(np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1))[:-1]]
    s[cid[cid >= 0]] = s_corner[cid >= 0]
    # boundary edges (in one face only), directed as in their face
    nf = len(fo) - 1
    nxt = np.arange(len(fv)) + 1
    nxt[fo[1:] - 1] = fo[:-1]
    a, b = fv, fv[nxt]
    key = np.sort(np.c_[a, b], axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    bnd = (cnt[inv.ravel()] == 1) & on[a] & on[b]
    inserts = {}
    for c in np.flatnonzero(bnd):  # boundary edges spanning a corner (few)
        sa, sb = s[a[c]], s[b[c]]
        arc = (sb - sa) % per
        if arc > 0.5 * per:
            continue  # not a short ring arc in the faces' direction: leave it
        rel = (s_corner - sa) % per
        ks = np.flatnonzero((rel > tol) & (rel < arc - tol))
        ks = ks[np.argsort(rel[ks])]
        ks = ks[cid[ks] != a[c]]
        ks = ks[cid[ks] != b[c]]
        if len(ks):
            inserts[c] = ks
    n_ins = 0
    if inserts:
        new_pts = []
        for ks in inserts.values():
            for k in ks:
                if cid[k] < 0:
                    cid[k] = len(XY) + len(new_pts)
                    new_pts.append(P[k])
        XY = np.vstack([XY, np.asarray(new_pts).reshape(-1, 2)])
        faces = []
        for f in range(nf):
            row = []
            for c in range(fo[f], fo[f + 1]):
                row.append(int(fv[c]))
                if c in inserts:
                    row.extend(int(cid[k]) for k in inserts[c])
                    n_ins += len(inserts[c])
            faces.append(row)
        fv, fo = _flat(faces)
    pcorner = np.full(len(XY), -1, np.int64)
    ok = cid >= 0
    pcorner[cid[ok]] = np.flatnonzero(ok)
    return XY, fv, fo, pcorner, n_ins


def _faces_list(fv, fo):
    return [fv[a:b] for a, b in zip(fo[:-1], fo[1:])]


def _flat(faces):
    faces = [f for f in faces if len(f) >= 3]
    fo = np.r_[0, np.cumsum([len(f) for f in faces])].astype(np.int64)
    fv = np.concatenate(faces).astype(np.int64) if faces else np.zeros(0, np.int64)
    return fv, fo


def _flat_geometry(XY, fv, fo):
    """Per face: shoelace area, perimeter (xy), via flat arrays."""
    n = len(fo) - 1
    fi = np.repeat(np.arange(n), np.diff(fo))
    nxt = np.arange(len(fv)) + 1
    nxt[fo[1:] - 1] = fo[:-1]
    p, q = XY[fv], XY[fv[nxt]]
    area = np.bincount(fi, 0.5 * (p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]), n)
    per = np.bincount(fi, np.linalg.norm(q - p, axis=1), n)
    return area, per, fi, nxt


def _apply_target(target, fv, fo):
    """Replace vertex ids by target ids, drop repeated consecutive ids inside each face."""
    g = target[fv]
    nxt = np.arange(len(fv)) + 1
    nxt[fo[1:] - 1] = fo[:-1]
    keep = g != g[nxt]
    fi = np.repeat(np.arange(len(fo) - 1), np.diff(fo))
    cnt = np.bincount(fi[keep], minlength=len(fo) - 1)
    return g[keep], np.r_[0, np.cumsum(cnt)].astype(np.int64)


def _drop_faces(fv, fo, drop):
    sizes = np.diff(fo)
    fi = np.repeat(np.arange(len(sizes)), sizes)
    keepv = ~drop[fi]
    return fv[keepv], np.r_[0, np.cumsum(sizes[~drop])].astype(np.int64)


def snap_small_boundary_cells(XY, fv, fo, polygon, edge_length, min_cell_area=0.25, min_width=0.15,
                              snap_distance=0.4, all_cells=False):
    """Collapse small boundary cells: each of their off-boundary corners closer than
    ``snap_distance * edge_length`` to the boundary is moved to its closest boundary point (welded
    into an on-boundary corner within 0.15 edge_length of that point). The collapsed cell vanishes,
    interior quads keep their 4 corners (one of them now on the boundary), so no valence-3 T-like
    vertex is left inside. Moves that would flip a face are undone. With ``all_cells`` every cell
    touching the boundary is a candidate (the decision is then per corner, by its distance to the
    boundary, so a whole strip of thin cells along the boundary collapses consistently).
    Returns (XY, fv, fo, n_moved)."""
    ring = LinearRing(polygon)
    XY_orig = XY
    on_ring = shapely.distance(shapely.points(XY), ring) < 1e-7 * edge_length
    area, per, fi, _ = _flat_geometry(XY, fv, fo)
    nf = len(fo) - 1
    touches = np.bincount(fi, on_ring[fv], nf) > 0
    l2 = edge_length ** 2
    small = touches & ((area < min_cell_area * l2) | (2 * area / per < min_width * edge_length))
    if all_cells:
        small = touches.copy()
    target = np.arange(len(XY))
    XY = XY.copy()
    cand = np.unique(fv[small[fi] & ~on_ring[fv]])
    if len(cand):
        pts = shapely.points(XY[cand])
        foot = shapely.get_coordinates(shapely.line_interpolate_point(ring, shapely.line_locate_point(ring, pts)))
        dist = np.linalg.norm(foot - XY[cand], axis=1)
        move = dist < snap_distance * edge_length
        ring_ids = np.nonzero(on_ring)[0]
        dc, jc = cKDTree(XY[ring_ids]).query(foot)
        weld = move & (dc < 0.15 * edge_length)
        target[cand[weld]] = ring_ids[jc[weld]]
        proj = move & ~weld
        XY[cand[proj]] = foot[proj]
    for _ in range(5):
        fv2, fo2 = _apply_target(target, fv, fo)
        a2, _, _, _ = _flat_geometry(XY, fv2, fo2)
        ok = np.diff(fo2) >= 3
        bad = ok & (a2 <= 1e-9 * l2) & ~small
        if not bad.any():
            break
        undo = np.unique(fv[bad[fi]])  # undo welds / projections touching a face that would flip
        target[undo] = undo
        XY[undo] = XY_orig[undo]
    drop = ~ok | (a2 <= 1e-9 * l2)
    fv2, fo2 = _drop_faces(fv2, fo2, drop)
    n_moved = int((target != np.arange(len(XY))).sum() + np.sum(np.any(XY != XY_orig, axis=1)))
    return XY, fv2, fo2, n_moved


def lift_to_surface(V, F, XY):
    """z of points XY by barycentric interpolation of V[:, 2] on the triangle mesh (V, F);
    points on or just outside the boundary use their closest point."""
    V2 = np.ascontiguousarray(np.c_[V[:, :2], np.zeros(len(V))], float)  # igl.AABB is 3D
    F = np.ascontiguousarray(F, np.int64)
    tree = igl.AABB()
    tree.init(V2, F)
    Q = np.ascontiguousarray(np.c_[XY[:, :2], np.zeros(len(XY))], float)
    _, fi, Cp = tree.squared_distance(V2, F, Q)
    fi = np.asarray(fi).ravel()
    A, B, C = V2[F[fi, 0]], V2[F[fi, 1]], V2[F[fi, 2]]
    L = igl.barycentric_coordinates(np.ascontiguousarray(Cp), np.ascontiguousarray(A), np.ascontiguousarray(B),
                                    np.ascontiguousarray(C))
    z = np.sum(L * V[F[fi], 2], axis=1)
    return z, fi


def _boundary_attributes(XY, polygon, support, edge_length, pcorner):
    P = np.asarray(polygon, float)
    n = len(P)
    A, B = P, np.roll(P, -1, axis=0)
    AB = B - A
    t = np.clip(np.einsum("vnj,nj->vn", XY[:, None, :] - A[None], AB) / np.sum(AB * AB, 1), 0, 1)
    proj = A[None] + t[..., None] * AB[None]
    dist = np.linalg.norm(XY[:, None, :] - proj, axis=2)
    e = np.argmin(dist, axis=1)
    on = dist[np.arange(len(XY)), e] < 1e-6 * edge_length
    on |= pcorner >= 0
    vs = np.full(len(XY), -1, np.int8)
    code = np.asarray(support, np.int8) if support is not None else np.full(n, SUPPORT_NONE, np.int8)
    vs[on] = code[e[on]]
    c = pcorner >= 0
    vs[c] = np.maximum(code[pcorner[c]], code[(pcorner[c] - 1) % n])
    edge = np.where(on, e, -1)
    edge[c] = pcorner[c]
    return on, vs, edge


def extract_quad_mesh(V, F, Fc, Ic, uv, polygon, edge_length, support=None, min_cell_area=0.25, min_width=0.15,
                      merge_boundary=True, snap_distance=0.4,
                      merge_cell_area=0.05, strip_distance=0.3):
    """PolyMesh record fields from a seamless parametrization on the cut mesh (Fc, Ic -> V)."""
    import time

    t0 = time.perf_counter()
    segs = isoline_segments(V[Ic][:, :2], Fc, uv)
    t1 = time.perf_counter()
    polys = polygonize_cells(segs, polygon, edge_length)
    t2 = time.perf_counter()
    n_merged = n_snapped = 0
    XY, fv, fo, pcorner = cells_to_polymesh(polys, polygon, edge_length)
    if merge_boundary:
        # corners closer than strip_distance * edge_length to the boundary: whole strips at once
        XY, fv, fo, n_snapped = snap_small_boundary_cells(XY, fv, fo, polygon, edge_length, min_cell_area, min_width,
                                                          strip_distance, all_cells=True)
        XY, fv, fo, n1 = snap_small_boundary_cells(XY, fv, fo, polygon, edge_length, min_cell_area, min_width,
                                                   snap_distance)
        n_snapped += n1
        # slivers left (corners farther away): allow a longer move before falling back to merging
        XY, fv, fo, n2 = snap_small_boundary_cells(XY, fv, fo, polygon, edge_length, 0.0, min_width,
                                                   max(snap_distance, 0.75))
        n_snapped += n2
        rings = shapely.linearrings(XY[fv], indices=np.repeat(np.arange(len(fo) - 1), np.diff(fo)))
        polys = list(shapely.polygons(rings))
        polys, n_merged = merge_small_boundary_cells(polys, polygon, edge_length, merge_cell_area, min_width)
        XY, fv, fo, pcorner = cells_to_polymesh(polys, polygon, edge_length)
    # corners lost by the clean-up (their face edge now cuts across them) go back in, exactly
    XY, fv, fo, pcorner, n_restored = restore_polygon_corners(XY, fv, fo, polygon, edge_length)
    z, _ = lift_to_surface(V, F, XY)
    on, vs, vedge = _boundary_attributes(XY, polygon, support, edge_length, pcorner)
    t3 = time.perf_counter()
    return {
        "V": np.c_[XY, z], "face_vertices": fv, "face_offsets": fo,
        "boundary_vertex": on, "vertex_support": vs, "polygon_corner": pcorner, "vertex_edge": vedge,
        "n_segments": len(segs), "n_merged_cells": int(n_merged), "n_snapped_vertices": int(n_snapped),
        "n_restored_corners": int(n_restored),
        "time_isolines_s": t1 - t0, "time_polygonize_s": t2 - t1, "time_mesh_s": t3 - t2,
    }
