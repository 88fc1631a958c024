"""BoundaryInput: the planar boundary polygon, its heights, support kinds and loads, and a quality
triangulation of the domain (paper section 4.1: "a triangle mesh" over the planform, x, y fixed).

Pure functions:

* :func:`make_boundary` checks and normalizes the user's polygon (counter-clockwise, no
  self-intersection, lists of the right length, loads in equilibrium) into a ``Boundary`` record;
* :func:`triangulate_domain` meshes it with libigl's bindings of Shewchuk's Triangle into a
  ``TriMesh`` record with boundary markers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from nodegraph.errors import NodeError
from nodegraph.node import Node, Output
from nodegraph.options import option

from .records import SUPPORT_KINDS

__all__ = ["BoundaryError", "BoundaryInput", "BoundaryOptions", "check_pslg", "corner_diagonals", "crease_pslg",
           "equilibrium_residual", "make_boundary", "select_creases", "triangulate_domain"]


class BoundaryError(ValueError):
    """Invalid boundary input; ``field`` names the offending parameter."""

    def __init__(self, message: str, field: str):
        super().__init__(message)
        self.field = field


def signed_area(P: np.ndarray) -> float:
    """Shoelace formula; positive for a counter-clockwise polygon (m^2). Evaluated in coordinates relative
    to the bounding box's corner, so that a polygon far from the origin loses no digits (a unit square at
    1e9 m) and a translated one gives the same area."""
    P = np.asarray(P, dtype=np.float64)
    Q = P - P.min(axis=0)
    x, y = Q[:, 0], Q[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


#: most triangles :func:`triangulate_domain` makes (the limit of 2 million triangles, with room for the
#: boundary points of a mesh at ``target_vertices`` = 1,000,000); larger meshes are refused beforehand from
#: :func:`estimate_mesh_size`
MAX_TRIANGLES = 2_200_000


def relative_coordinates(P: np.ndarray) -> np.ndarray:
    """``P`` relative to its bounding box's corner, rounded to multiples of a power of two q about 1e-12 of
    the span: the coordinates the mesh is computed in. A translated copy of the polygon (P + d, each
    coordinate rounded to a double) then gives the same numbers, bit for bit, unless d's rounding error
    (~1e-16 |d|) straddles a grid half-step, so Triangle, whose decisions turn on exact predicates, builds the
    same mesh. The shift is at most q/2 (5e-13 of the span)."""
    P = np.asarray(P, dtype=np.float64)
    R = P - P.min(axis=0)
    span = float(np.ptp(P, axis=0).max())
    if not span > 0 or not np.isfinite(span):
        return R
    q = 2.0 ** (math.ceil(math.log2(span)) - 40)
    return np.round(R / q) * q


def estimate_mesh_size(P: np.ndarray, edge_length: float | None = None, target_vertices: int | None = None) -> dict:
    """Work of :func:`triangulate_domain` estimated before anything is allocated (O(n) in the polygon).

    ``h`` is the edge length (given, or from ``target_vertices`` as in triangulate_domain); boundary points
    = sum over polygon edges of ceil(l_e / h) (Triangle may add none); the triangles of an equilateral mesh
    of edge ``lfs``: A / (sqrt(3)/4 lfs^2), where the local feature size ``lfs`` = min(h, 2A/perimeter): a
    domain thinner than h (a sliver, 2A/perimeter being about its width) forces triangles as small as its
    width. Returns a dict with ``h``, ``area_m2``, ``width_m``, ``boundary_points``, ``triangles``
    (floats, possibly inf)."""
    P = np.asarray(P, dtype=np.float64)
    area = abs(signed_area(P))
    elen = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    perim = float(elen.sum())
    with np.errstate(all="ignore"):
        if edge_length is None:
            tv = max(int(target_vertices if target_vertices is not None else 1000), 3)
            h = float(np.sqrt(2.0 * area / (np.sqrt(3.0) * tv)))
        else:
            h = float(edge_length)
        width = 2.0 * area / perim if perim > 0 else 0.0
        lfs = min(h, width) if width > 0 else h
        boundary = float(np.sum(np.ceil(np.float64(elen) / np.float64(h)))) if h > 0 else float("inf")
        tris = float(np.float64(area) / np.float64(lfs) / np.float64(lfs) / (np.sqrt(3.0) / 4.0)) if lfs > 0 \
            else float("inf")
    return {"h": h, "area_m2": area, "width_m": width, "boundary_points": max(boundary, float(len(P))),
            "triangles": tris + boundary}


def mesh_size_error(P: np.ndarray, edge_length: float | None = None, target_vertices: int | None = None) -> str | None:
    """A message refusing the triangulation with the numbers, or None if it fits :data:`MAX_TRIANGLES`."""
    est = estimate_mesh_size(P, edge_length, target_vertices)
    if est["triangles"] <= MAX_TRIANGLES:
        return None
    why = (f"the domain is about {est['width_m']:.3g} m wide (2 area / perimeter), thinner than the edge length, "
           "so triangles must be as small as its width; " if est["width_m"] < est["h"] else "")
    return (f"the triangulation would need about {est['triangles']:.3g} triangles ({why}edge length "
            f"{est['h']:.3g} m, area {est['area_m2']:.3g} m^2, {est['boundary_points']:.3g} boundary points); "
            f"the limit is {MAX_TRIANGLES:,}")


def equilibrium_residual(P: np.ndarray, forces: np.ndarray) -> tuple[np.ndarray, float]:
    """Net force (N, 2-vector) and net moment about the polygon's vertex centroid (N*m, +z is ccw)."""
    net = forces.sum(axis=0)
    r = P - P.mean(axis=0)
    moment = float(np.sum(r[:, 0] * forces[:, 1] - r[:, 1] * forces[:, 0]))
    return net, moment


def _edge_pairs_near(P: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray]:
    """Pairs i < j of non-adjacent polygon edges whose bounding boxes (grown by ``pad``) overlap: a superset
    of the pairs that can intersect, from an STR tree (O(n log n) plus the pairs found), not all n^2 pairs."""
    import shapely

    n = len(P)
    A, B = P, np.roll(P, -1, axis=0)
    lo, hi = np.minimum(A, B) - pad, np.maximum(A, B) + pad
    boxes = shapely.box(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1])
    i, j = shapely.STRtree(boxes).query(boxes)
    keep = (j >= i + 2) & ~((i == 0) & (j == n - 1))  # adjacent edges share a vertex
    return i[keep].astype(np.int64), j[keep].astype(np.int64)


def _self_intersection(P: np.ndarray) -> tuple[int, int] | None:
    """Return a pair of non-adjacent edges (i, j) that intersect, or None. Vectorized over the candidate
    pairs of :func:`_edge_pairs_near` (memory O(n + pairs), not O(n^2))."""
    A, B = P, np.roll(P, -1, axis=0)
    scale0 = max(float(np.ptp(P[:, 0])), float(np.ptp(P[:, 1])), 1e-300)
    i, j = _edge_pairs_near(P, 2e-12 * scale0 + 1e-12)
    if len(i) == 0:
        return None
    order = np.lexsort((j, i))
    i, j = i[order], j[order]

    def orient(p, q, r):
        return (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])

    a, b, c, d = A[i], B[i], A[j], B[j]
    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    scale = max(float(np.ptp(P[:, 0])), float(np.ptp(P[:, 1])), 1e-300) ** 2
    tol = 1e-12 * scale
    proper = (o1 * o2 < -tol * tol) & (o3 * o4 < -tol * tol)

    def on_seg(p, q, r, o):  # r collinear with p-q and within its box
        lo, hi = np.minimum(p, q) - 1e-12, np.maximum(p, q) + 1e-12
        return (np.abs(o) <= tol) & np.all((lo <= r) & (r <= hi), axis=1)

    touch = on_seg(a, b, c, o1) | on_seg(a, b, d, o2) | on_seg(c, d, a, o3) | on_seg(c, d, b, o4)
    hit = np.flatnonzero(proper | touch)
    if len(hit) == 0:
        return None
    return int(i[hit[0]]), int(j[hit[0]])


def _per_item(value, n: int, name: str, what: str, kind=float):
    """Broadcast one value to n items, or check a list has n items."""
    if isinstance(value, (list, tuple, np.ndarray)):
        if len(value) != n:
            raise BoundaryError(f"{name} has {len(value)} entries but the polygon has {n} {what}", name)
        return list(value)
    return [value] * n


def make_boundary(polygon, z=0.0, support="fixed", forces=None, equilibrium_tol: float = 1e-6) -> dict:
    """Check and normalize a boundary polygon into a ``Boundary`` record (see nodes/records.py).

    polygon: [[x, y], ...] in m, at least 3 vertices, not self-intersecting; clockwise input is
      reoriented (vertex 0 stays vertex 0; per-vertex and per-edge lists are remapped with it).
    z: one height or one per vertex (m).
    support: one kind or one per edge i = (v_i, v_{i+1}): "fixed", "free_z" or "none" (Fig. 10).
    forces: optional [[fx, fy], ...] per vertex (N), must be in equilibrium: |net force| and
      |net moment| / span within ``equilibrium_tol`` times the sum of |f_i|.
    """
    try:
        P = np.asarray(polygon, dtype=np.float64)
    except (TypeError, ValueError):
        raise BoundaryError("polygon must be a list of [x, y] pairs of numbers (m)", "polygon") from None
    if P.ndim != 2 or P.shape[1] != 2:
        raise BoundaryError(f"polygon must be a list of [x, y] pairs, got an array of shape {P.shape}", "polygon")
    n = len(P)
    if n < 3:
        raise BoundaryError(f"polygon needs at least 3 vertices, got {n}", "polygon")
    if n - 2 > MAX_TRIANGLES:  # every vertex is a mesh vertex: such a polygon cannot be meshed, stop early
        raise BoundaryError(f"polygon has {n} vertices; its triangulation would exceed the limit of "
                            f"{MAX_TRIANGLES:,} triangles", "polygon")
    if not np.all(np.isfinite(P)):
        raise BoundaryError("polygon has non-finite coordinates", "polygon")
    span = float(np.hypot(*np.ptp(P, axis=0)))
    elen = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    if np.any(elen <= 1e-12 * span):
        k = int(np.argmin(elen))
        raise BoundaryError(f"polygon vertices {k} and {(k + 1) % n} coincide (zero-length edge {k})", "polygon")
    hit = _self_intersection(P)
    if hit is not None:
        raise BoundaryError(f"polygon is self-intersecting: edge {hit[0]} ({hit[0]}-{(hit[0] + 1) % n}) crosses "
                            f"edge {hit[1]} ({hit[1]}-{(hit[1] + 1) % n})", "polygon")
    if abs(signed_area(P)) <= 1e-12 * span * span:
        raise BoundaryError(f"polygon has (almost) zero area ({signed_area(P):.3g} m^2 for a span of {span:.3g} m): "
                            "its vertices are collinear", "polygon")
    zs = np.asarray(_per_item(z, n, "z", "vertices"), dtype=np.float64)
    supp = _per_item(support, n, "support", "edges")
    bad = [s for s in supp if s not in SUPPORT_KINDS]
    if bad:
        raise BoundaryError(f"support kind {bad[0]!r} is not one of {list(SUPPORT_KINDS)}", "support")
    codes = np.array([SUPPORT_KINDS.index(s) for s in supp], dtype=np.int8)
    has_forces = forces is not None
    if has_forces:
        Fo = np.asarray(forces, dtype=np.float64)
        if Fo.shape != (n, 2):
            raise BoundaryError(f"forces must be one [fx, fy] per polygon vertex: expected shape ({n}, 2), got "
                                f"{Fo.shape}", "forces")
    else:
        Fo = np.zeros((n, 2))
    reoriented = signed_area(P) < 0
    if reoriented:
        vmap = (-np.arange(n)) % n          # new vertex k is old vertex -k
        emap = (-np.arange(n) - 1) % n      # new edge k (v'_k, v'_{k+1}) is old edge -k-1
        P, zs, Fo, codes = P[vmap], zs[vmap], Fo[vmap], codes[emap]
    if has_forces:
        net, moment = equilibrium_residual(P, Fo)
        scale = float(np.linalg.norm(Fo, axis=1).sum())
        if scale == 0.0:
            raise BoundaryError("all forces are zero", "forces")
        if np.linalg.norm(net) > equilibrium_tol * scale or abs(moment) > equilibrium_tol * scale * span:
            raise BoundaryError(
                f"forces are not in equilibrium: net force ({net[0]:.6g}, {net[1]:.6g}) N, net moment "
                f"{moment:.6g} N*m about the vertex centroid (tolerance {equilibrium_tol:g} of the total "
                f"{scale:.6g} N)", "forces")
    return {
        "polygon": P, "z": zs, "support": codes, "forces": Fo, "has_forces": bool(has_forces),
        "reoriented": bool(reoriented), "span": span,
    }


def _subdivide_boundary(P: np.ndarray, h: float):
    """Points along the polygon at spacing <= h; returns points, edge index, corner index."""
    n = len(P)
    pts, edge, corner = [], [], []
    for i in range(n):  # loop over polygon edges (few), not mesh elements
        a, b = P[i], P[(i + 1) % n]
        k = max(1, int(math.ceil(np.linalg.norm(b - a) / h - 1e-9)))
        t = np.arange(k) / k
        pts.append(a + t[:, None] * (b - a))
        edge.append(np.full(k, i))
        corner.append(np.r_[i, np.full(k - 1, -1)])
    return np.vstack(pts), np.concatenate(edge), np.concatenate(corner)


def harmonic_extension(V2: np.ndarray, F: np.ndarray, fixed: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Solve the cotangent Laplace equation with Dirichlet values on ``fixed`` vertices."""
    import igl

    n = len(V2)
    L = igl.cotmatrix(np.c_[V2, np.zeros(n)], F)
    free = np.setdiff1d(np.arange(n), fixed)
    out = np.zeros(n)
    out[fixed] = values
    if len(free):
        Lff = sp.csc_matrix(L[free][:, free])
        rhs = -L[free][:, fixed] @ values
        out[free] = spla.splu(Lff).solve(rhs)
    return out


def _segments_inside(P: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Per pair (i[k], j[k]) of polygon vertices: does the open segment between them lie in the interior of
    the polygon? ``contains`` rejects segments that leave the domain or lie on its boundary; a segment that
    touches the boundary between its ends (through a reflex vertex) is rejected too."""
    import shapely

    poly = shapely.Polygon(P)
    inside = shapely.contains(poly, shapely.linestrings(np.stack([P[i], P[j]], axis=1)))
    d = P[j] - P[i]
    touch = shapely.intersects(shapely.boundary(poly),
                               shapely.linestrings(np.stack([P[i] + 1e-9 * d, P[j] - 1e-9 * d], axis=1)))
    return inside & ~touch


def corner_diagonals(P: np.ndarray) -> np.ndarray:
    """Pairs (i, j) of polygon vertices whose straight segment lies inside the polygon (open segment in the
    interior; edges and segments along the boundary excluded): the lines along which a 2D optimal truss
    can carry a concentrated bar between two loaded points or corners (Michell trusses under point loads
    at the corners). A mesh conforming to them lets a piecewise-polynomial Airy potential crease exactly
    there (section 2.3: a crease of φ is a member), see :func:`triangulate_domain` ``creases``.
    """
    P = np.asarray(P, float)
    n = len(P)
    i, j = np.triu_indices(n, 1)
    keep = ((j - i) % n != 1) & ((i - j) % n != 1)
    i, j = i[keep], j[keep]
    if not len(i):
        return np.zeros((0, 2), np.int64)
    ok = _segments_inside(P, i, j)
    return np.c_[i[ok], j[ok]].astype(np.int64)


def _int_pairs(creases) -> np.ndarray:
    """``creases`` given as a list of [i, j] pairs of integers, as an (m, 2) int64 array (a non-integer such
    as 0.5 is refused, never truncated)."""
    msg = "creases must be 'corner_diagonals' or a list of [i, j] pairs of polygon vertex indices (integers)"
    if not isinstance(creases, (list, tuple, np.ndarray)):
        raise BoundaryError(f"{msg}, got {type(creases).__name__}", "creases")
    items = list(creases)
    for k, pair in enumerate(items):
        if not (isinstance(pair, (list, tuple, np.ndarray)) and len(pair) == 2):
            raise BoundaryError(f"{msg}: creases[{k}] is not a pair", "creases")
        for x in pair:
            if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)):
                raise BoundaryError(f"{msg}: creases[{k}] holds {str(x)[:40]}, not an integer index", "creases")
    try:
        return np.asarray(items, dtype=np.int64).reshape(-1, 2)
    except OverflowError:
        raise BoundaryError(f"{msg}: an index is out of range", "creases") from None


def _crease_pairs(creases, boundary: dict) -> np.ndarray:
    """The ``creases`` argument of :func:`triangulate_domain` as (m, 2) vertex pairs of the (reoriented)
    polygon, checked: indices of the polygon as given, every segment inside the domain."""
    P = boundary["polygon"]
    n = len(P)
    if isinstance(creases, str):
        if creases != "corner_diagonals":
            raise BoundaryError(f"creases must be 'corner_diagonals' or a list of [i, j] polygon vertex pairs, "
                                f"got {creases!r}", "creases")
        return corner_diagonals(P)
    given = _int_pairs(creases)
    if len(given) and (given.min() < 0 or given.max() >= n or np.any(given[:, 0] == given[:, 1])):
        raise BoundaryError(f"creases: polygon vertex indices must be distinct and in 0..{n - 1}", "creases")
    C = (-given) % n if boundary.get("reoriented") else given  # make_boundary maps old vertex k to -k
    bad = ~_segments_inside(P, C[:, 0], C[:, 1]) if len(C) else np.zeros(0, bool)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise BoundaryError(f"creases[{k}]: the segment between polygon vertices {given[k].tolist()} leaves the "
                            "domain or runs along its boundary", "creases")
    return C


def select_creases(P: np.ndarray, C: np.ndarray, h: float, forces: np.ndarray | None = None,
                   min_angle_deg: float = 15.0, min_gap: float = 0.5, max_points: int | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The crease segments a quality mesh of edge length h can contain: greedily, candidates (m,2) polygon
    vertex pairs in the order (both ends loaded, one end loaded, none; longer first), each kept only if

    * it meets every kept crease and polygon edge it crosses at >= ``min_angle_deg`` (a shallow crossing
      forces slivers),
    * its crossing points lie >= ``min_gap`` h from every node found so far (polygon vertices, earlier
      crossings) unless they coincide with one (within 1e-9 h: concurrent diagonals share a node),
    * it passes >= ``min_gap`` h from every polygon vertex that is not one of its ends, and makes
      >= ``min_angle_deg`` with the polygon edges and kept creases at its two ends,
    * the kept creases need at most ``max_points`` mesh points of their own (crossings + points at
      spacing h along them; default: no bound).

    Near-coincident crossings and nearly collinear segments are what made Triangle crash or refine to
    thousands of sliver triangles; a dropped crease only means that a bar along it is smeared over a
    band of triangles (the P2 value stays an upper bound). Returns (kept pairs (k,2), dropped pairs)."""
    P = np.asarray(P, float)
    n = len(P)
    C = np.asarray(C, np.int64).reshape(-1, 2)
    if not len(C):
        return C, C
    loaded = np.zeros(n, bool) if forces is None else np.linalg.norm(np.asarray(forces, float), axis=1) > 0
    nl = loaded[C[:, 0]].astype(int) + loaded[C[:, 1]]
    length = np.linalg.norm(P[C[:, 1]] - P[C[:, 0]], axis=1)
    order = np.lexsort((-length, -nl))
    sin_min = math.sin(math.radians(min_angle_deg))
    gap, eps = min_gap * h, 1e-9 * h
    nodes = [p for p in P]
    segs_a, segs_b = [P[i] for i in range(n)], [P[(i + 1) % n] for i in range(n)]  # boundary edges first
    ends = [(i, (i + 1) % n) for i in range(n)]
    kept, dropped = [], []
    n_points = 0.0
    for c in order:  # few candidates (< n^2 / 2), each checked against the few kept segments
        i, j = int(C[c, 0]), int(C[c, 1])
        a, b = P[i], P[j]
        d = b - a
        L = float(np.linalg.norm(d))
        u = d / L
        ok = True
        # polygon vertices near the open segment
        others = np.setdiff1d(np.arange(n), [i, j])
        w = P[others] - a
        t = w @ u
        dist = np.abs(w[:, 0] * u[1] - w[:, 1] * u[0])
        if np.any((t > -gap) & (t < L + gap) & (dist < gap)):
            ok = False
        new_nodes = []
        if ok:
            SA, SB = np.asarray(segs_a), np.asarray(segs_b)
            E = SB - SA
            den = d[0] * E[:, 1] - d[1] * E[:, 0]
            Ln = np.linalg.norm(E, axis=1)
            sin = np.abs(den) / (L * Ln)
            share = np.array([(i in e) or (j in e) for e in ends])
            # angle at a shared end (with the segments through P[i] or P[j])
            for k in np.flatnonzero(share):
                e0, e1 = ends[k]
                at = i if i in (e0, e1) else j
                other = e1 if e0 == at else e0
                v1 = (P[j] if at == i else P[i]) - P[at]
                v2 = P[other] - P[at]
                cs = abs(v1[0] * v2[1] - v1[1] * v2[0]) / (np.linalg.norm(v1) * np.linalg.norm(v2))
                if cs < sin_min and float(v1 @ v2) > 0:
                    ok = False
                    break
            if ok:
                par = np.abs(den) < 1e-12 * L * Ln
                r = SA - a
                with np.errstate(divide="ignore", invalid="ignore"):
                    tt = (r[:, 0] * E[:, 1] - r[:, 1] * E[:, 0]) / den
                    ss = (r[:, 0] * d[1] - r[:, 1] * d[0]) / den
                cross = ~par & ~share & (tt > eps / L) & (tt < 1 - eps / L) & (ss > -eps / Ln) & (ss < 1 + eps / Ln)
                if np.any(cross & (sin < sin_min)):
                    ok = False
                else:
                    X = a + tt[cross, None] * d
                    N = np.asarray(nodes)
                    for x in X:
                        dn = np.linalg.norm(N - x, axis=1)
                        if np.any((dn < gap) & (dn > eps)):
                            ok = False
                            break
                        if not np.any(dn <= eps):
                            new_nodes.append(x)
                    if ok and len(new_nodes) > 1:
                        Q = np.asarray(new_nodes)
                        dq = np.linalg.norm(Q[:, None] - Q[None], axis=2) + np.eye(len(Q)) * 1e300
                        if np.any((dq < gap) & (dq > eps)):
                            ok = False
        if ok and max_points is not None:
            ok = n_points + len(new_nodes) + L / h <= max_points
        if ok:
            kept.append((i, j))
            n_points += len(new_nodes) + L / h
            nodes.extend(new_nodes)
            segs_a.append(a)
            segs_b.append(b)
            ends.append((i, j))
        else:
            dropped.append((i, j))
    return np.asarray(kept, np.int64).reshape(-1, 2), np.asarray(dropped, np.int64).reshape(-1, 2)


def crease_pslg(P: np.ndarray, Pb: np.ndarray, corner_node: np.ndarray, C: np.ndarray, h: float):
    """The creases as a planar straight-line graph for Triangle: points (Pb first, then crease points) and
    segments that meet only at shared end points. Each crease (polygon vertex pair) is cut at its crossings
    with the other creases (nodes shared within 1e-9 h) and every piece is split evenly at spacing <= h.
    Returns (points (N,2), segments (k,2) int64 into points, the crease ones only)."""
    C = np.asarray(C, np.int64).reshape(-1, 2)
    pts = [np.asarray(Pb, float)]
    npts = len(Pb)
    segs = []
    if not len(C):
        return pts[0], np.zeros((0, 2), np.int64)
    A, B = P[C[:, 0]], P[C[:, 1]]
    D = B - A
    eps = 1e-9 * h
    # crossings of every pair (vectorized): parameters t on crease a, s on crease b
    ia, ib = np.triu_indices(len(C), 1)
    den = D[ia, 0] * D[ib, 1] - D[ia, 1] * D[ib, 0]
    r = A[ib] - A[ia]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (r[:, 0] * D[ib, 1] - r[:, 1] * D[ib, 0]) / den
        sb = (r[:, 0] * D[ia, 1] - r[:, 1] * D[ia, 0]) / den
    La, Lb = np.linalg.norm(D[ia], axis=1), np.linalg.norm(D[ib], axis=1)
    hit = (np.abs(den) > 0) & (t * La > eps) & ((1 - t) * La > eps) & (sb * Lb > eps) & ((1 - sb) * Lb > eps)
    X = A[ia[hit]] + t[hit, None] * D[ia[hit]]
    # shared crossing nodes (concurrent creases)
    node_id = np.zeros(0, np.int64)
    if len(X):
        from scipy.sparse.csgraph import connected_components
        from scipy.spatial import cKDTree

        pairs = cKDTree(X).query_pairs(eps, output_type="ndarray")
        g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(X), len(X)))
        _, lab = connected_components(g, directed=False)
        _, first, node_id = np.unique(lab, return_index=True, return_inverse=True)
        pts.append(X[first])
        node_id = npts + node_id
        npts += len(first)
    on = [[] for _ in range(len(C))]  # (t, point id) per crease
    for q, (ka, kb) in enumerate(zip(ia[hit], ib[hit])):
        on[ka].append((float(t[hit][q]), int(node_id[q])))
        on[kb].append((float(sb[hit][q]), int(node_id[q])))
    for k in range(len(C)):  # few creases
        mid = sorted({pid: tk for tk, pid in sorted(on[k], reverse=True)}.items(), key=lambda x: x[1])
        chain = [(0.0, int(corner_node[C[k, 0]]))] + [(tk, pid) for pid, tk in mid] + [(1.0, int(corner_node[C[k, 1]]))]
        for (t0, p0), (t1, p1) in zip(chain[:-1], chain[1:]):
            a = A[k] + t0 * D[k]
            b = A[k] + t1 * D[k]
            m = max(1, int(math.ceil(np.linalg.norm(b - a) / h - 1e-9)))
            inner = a + (np.arange(1, m) / m)[:, None] * (b - a)
            ids = np.r_[p0, npts + np.arange(len(inner)), p1]
            pts.append(inner)
            npts += len(inner)
            segs.append(np.c_[ids[:-1], ids[1:]])
    return np.vstack(pts), np.vstack(segs).astype(np.int64)


def check_pslg(points: np.ndarray, segments: np.ndarray, scale: float) -> str | None:
    """What Triangle must not be given: None if the points are distinct (> 1e-9 scale apart), every segment
    has two distinct ends and no two segments meet except at a shared end point; else the problem."""
    import shapely
    from scipy.spatial import cKDTree

    X = np.asarray(points, float)
    S = np.asarray(segments, np.int64)
    close = cKDTree(X).query_pairs(1e-9 * scale, output_type="ndarray")
    if len(close):
        return f"{len(close)} pair(s) of (nearly) duplicate points, e.g. {X[close[0, 0]].tolist()}"
    if np.any(S[:, 0] == S[:, 1]):
        return "a segment of zero length"
    lines = shapely.linestrings(np.stack([X[S[:, 0]], X[S[:, 1]]], axis=1))
    tree = shapely.STRtree(lines)
    a, b = tree.query(lines, predicate="intersects")
    keep = a < b
    a, b = a[keep], b[keep]
    shared = (S[a, 0] == S[b, 0]) | (S[a, 0] == S[b, 1]) | (S[a, 1] == S[b, 0]) | (S[a, 1] == S[b, 1])
    bad = ~shared
    if np.any(shared):  # segments with a shared end may only touch there
        inter = shapely.intersection(lines[a[shared]], lines[b[shared]])
        bad[np.flatnonzero(shared)] = shapely.get_type_id(inter) != 0  # 0: a point
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        return f"segments {S[a[k]].tolist()} and {S[b[k]].tolist()} cross or overlap"
    return None


def _triangle_guarded(V, E, flags):
    """igl.triangle.triangulate in a forked child process: a crash of Triangle (a segmentation fault on
    inputs it cannot handle) becomes a RuntimeError here instead of killing the process."""
    import multiprocessing as mp

    import igl.triangle

    try:
        ctx = mp.get_context("fork")
    except ValueError:  # no fork on this platform: in-process
        return igl.triangle.triangulate(V, E, flags=flags)[:2]
    recv, send = ctx.Pipe(duplex=False)

    def child():
        import faulthandler

        faulthandler.disable()  # a crash is reported by the parent, without the child's traceback dump
        try:
            out = igl.triangle.triangulate(V, E, flags=flags)
            send.send(("ok", np.asarray(out[0]), np.asarray(out[1])))
        except BaseException as e:  # noqa: BLE001 - reported to the parent
            send.send(("error", f"{type(e).__name__}: {e}", None))
        finally:
            send.close()

    proc = ctx.Process(target=child, daemon=True)
    try:
        proc.start()
    except (AssertionError, OSError):  # e.g. inside a daemonic worker process, which may not have children
        send.close()
        recv.close()
        return igl.triangle.triangulate(V, E, flags=flags)[:2]
    send.close()
    try:
        msg = recv.recv()
    except EOFError:
        msg = None
    proc.join()
    if msg is None:
        raise RuntimeError(f"Triangle crashed on this input (exit code {proc.exitcode})")
    if msg[0] != "ok":
        raise RuntimeError(f"Triangle failed: {msg[1]}")
    return msg[1], msg[2]


def triangulate_domain(boundary: dict, edge_length: float | None = None, target_vertices: int | None = None,
                       min_angle_deg: float = 30.0, creases=None, info: dict | None = None) -> dict:
    """Quality triangulation of the boundary polygon (``TriMesh`` record, nodes/records.py).

    edge_length: target edge length (m); or target_vertices: approximate vertex count. The boundary is
    split evenly per polygon edge and Triangle may not add boundary points ("Y"), so every boundary
    vertex is known to lie on its polygon edge. Interior z is the harmonic extension of the boundary heights.
    creases: optional (m, 2) pairs of polygon vertex indices, or "corner_diagonals"
    (:func:`corner_diagonals`): straight segments between those vertices become chains of mesh edges
    (Triangle constraint segments; crossings are split by Triangle), so that a potential that is
    piecewise polynomial on the mesh can crease along them. They count in ``target_vertices`` only through
    the same edge length. The crease lines are cut at their crossings and split at spacing <= h here
    (:func:`crease_pslg`), so Triangle gets a graph whose segments meet only at end points
    (:func:`check_pslg`); "corner_diagonals" keeps only the diagonals a quality mesh can hold
    (:func:`select_creases`: no crossing or end angle < 15 deg, no crossing or vertex within 0.5 h of another
    node, at most 35 % of the mesh points on creases);
    a crease list given by the user that breaks these rules is an error naming the crease. Triangle runs in a
    forked child process, so a crash of it is an error, not the end of the process. ``info`` (optional
    dict) receives n_creases, n_creases_dropped.
    """
    P_abs = boundary["polygon"]
    ref = P_abs.min(axis=0)
    P = relative_coordinates(P_abs)
    area = signed_area(P)
    derived = edge_length is None
    if edge_length is None:
        if target_vertices is None:
            target_vertices = 1000
        # an equilateral mesh of edge h has about 2 A / (sqrt(3) h^2) vertices
        edge_length = math.sqrt(2.0 * area / (math.sqrt(3.0) * max(int(target_vertices), 3)))
    h = float(edge_length)
    if not h > 0:
        raise BoundaryError("edge_length must be positive", "edge_length")
    err = mesh_size_error(P, h)
    if err is not None:
        if derived:
            raise BoundaryError(f"target_vertices {target_vertices}: {err}", "target_vertices")
        raise BoundaryError(f"edge_length {h:.3g} m: {err}", "edge_length")
    # an edge length beyond the span meshes like the span (one boundary segment per polygon edge, no area
    # bound): clamp it, so that h^2 cannot overflow into Triangle's flags
    span = float(np.hypot(*np.ptp(P, axis=0)))
    h_mesh = min(h, span)
    Pb, b_edge, b_corner = _subdivide_boundary(P, h_mesh)
    nb = len(Pb)
    E = np.c_[np.arange(nb), (np.arange(nb) + 1) % nb].astype(np.int64)
    points = Pb
    n_creases = n_dropped = 0
    origin, scale = Pb.min(axis=0), float(np.ptp(Pb, axis=0).max())
    if creases is not None:
        C = _crease_pairs(creases, boundary)
        forces = boundary["forces"] if boundary.get("has_forces") else None
        if isinstance(creases, str):
            # at most a third of the mesh's points on the creases (about 2 A / (sqrt(3) h^2) in all)
            max_points = int(0.35 * 2.0 * area / (math.sqrt(3.0) * h * h))
            kept, dropped = select_creases(P, C, h, forces, max_points=max_points)
        else:
            kept, dropped = select_creases(P, C, h, forces)
            if len(dropped):
                raise BoundaryError(f"creases: the segment between polygon vertices {dropped[0].tolist()} crosses "
                                    "another crease or a polygon edge at less than 15 deg, or passes within 0.5 edge "
                                    "lengths of a vertex or crossing that is not on it: no quality mesh contains it",
                                    "creases")
        n_creases, n_dropped = len(kept), len(dropped)
        corner_node = np.flatnonzero(b_corner >= 0)[np.argsort(b_corner[b_corner >= 0])]
        points, cseg = crease_pslg(P, Pb, corner_node, kept, h)
        E = np.vstack([E, cseg])
    problem = check_pslg(points, E, scale)
    if problem is not None:
        raise BoundaryError(f"cannot triangulate: {problem}", "creases" if creases is not None else "polygon")
    if info is not None:
        info.update({"n_creases": int(n_creases), "n_creases_dropped": int(n_dropped)})
    # Triangle keeps triangles well below the area bound; 1.6x calibrates the median edge to about h
    max_area = 1.6 * math.sqrt(3) / 4 * h_mesh * h_mesh
    # Triangle parses "a<area>" with digits and '.' only (an exponent would be read as further flags and
    # crash it), so work in unit-scaled coordinates and write the area bound in fixed point
    flags = f"pq{min_angle_deg:.6f}a{max_area / scale**2:.15f}YQ"
    try:
        V2, F = _triangle_guarded(np.ascontiguousarray((points - origin) / scale), np.ascontiguousarray(E), flags)
    except RuntimeError as e:
        raise BoundaryError(f"triangulation failed: {e}", "creases" if creases is not None else "polygon") from None
    V2 = np.ascontiguousarray(V2[:, :2], dtype=np.float64) * scale + origin
    if not np.allclose(V2[:nb], Pb, rtol=0, atol=1e-9 * scale):
        raise RuntimeError("Triangle reordered the boundary vertices")  # guarded by flag Y; a bug if hit
    V2[:nb] = Pb  # the input points, exactly
    F = np.ascontiguousarray(F, dtype=np.int64)
    # orient faces counter-clockwise
    a, b, c = V2[F[:, 0]], V2[F[:, 1]], V2[F[:, 2]]
    cw = ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])) < 0
    F[cw] = F[cw][:, [0, 2, 1]]
    nv = len(V2)
    codes = boundary["support"]
    n = len(P)
    vertex_edge = np.full(nv, -1, dtype=np.int64)
    vertex_edge[:nb] = b_edge
    vertex_corner = np.full(nv, -1, dtype=np.int64)
    vertex_corner[:nb] = b_corner
    vertex_support = np.full(nv, -1, dtype=np.int8)
    vertex_support[:nb] = codes[b_edge]
    is_c = b_corner >= 0
    vertex_support[:nb][is_c] = np.maximum(codes[b_corner[is_c]], codes[(b_corner[is_c] - 1) % n])
    # boundary heights: linear along each polygon edge
    zP = boundary["z"]
    L_e = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    t = np.linalg.norm(Pb - P[b_edge], axis=1) / L_e[b_edge]
    zb = (1 - t) * zP[b_edge] + t * zP[(b_edge + 1) % n]
    z = harmonic_extension(V2, F, np.arange(nb), zb)
    boundary_vertex = np.zeros(nv, dtype=bool)
    boundary_vertex[:nb] = True
    return {
        "V": np.c_[V2 + ref, z], "F": F, "boundary_loop": np.arange(nb, dtype=np.int64),
        "boundary_vertex": boundary_vertex,
        "vertex_edge": vertex_edge, "vertex_corner": vertex_corner, "vertex_support": vertex_support,
        "edge_length": h,
    }


def mesh_summary(mesh: dict) -> dict:
    V, F = mesh["V"], mesh["F"]
    e = np.r_[V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 1]], V[F[:, 0]] - V[F[:, 2]]][:, :2]
    el = np.linalg.norm(e, axis=1)
    a, b, c = V[F[:, 0], :2], V[F[:, 1], :2], V[F[:, 2], :2]
    ab, ac, bc = b - a, c - a, c - b

    def ang(u, v):
        cos = np.sum(u * v, 1) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
        return np.degrees(np.arccos(np.clip(cos, -1, 1)))

    min_angle = np.minimum(np.minimum(ang(ab, ac), ang(-ab, bc)), ang(-ac, -bc))
    return {
        "vertices": int(len(V)), "faces": int(len(F)), "boundary_vertices": int(mesh["boundary_vertex"].sum()),
        "median_edge_length_m": float(np.median(el)), "min_angle_deg": float(min_angle.min()),
    }


def _polygon_array_error(polygon):
    """``(P (n,2), None)`` for a polygon of at least 3 finite [x, y] pairs, else ``(None, the error)``."""
    try:
        P = np.asarray(polygon, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        return None, BoundaryError("polygon must be a list of [x, y] pairs of numbers (m)", "polygon")
    if P.ndim != 2 or P.shape[1] != 2:
        return None, BoundaryError(f"polygon must be a list of [x, y] pairs, got an array of shape {P.shape}",
                                   "polygon")
    n = len(P)
    if n < 3:
        return None, BoundaryError(f"polygon needs at least 3 vertices, got {n}", "polygon")
    if not np.all(np.isfinite(P)):
        return None, BoundaryError("polygon has non-finite coordinates", "polygon")
    return P, None


def _edge_and_list_errors(params: dict, P: np.ndarray) -> list[BoundaryError]:
    """Zero-length polygon edges, z / support lists of the wrong length, unknown support kinds."""
    errors: list[BoundaryError] = []
    n = len(P)
    elen = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
    if np.any(elen <= 1e-12 * float(np.hypot(*np.ptp(P, axis=0)))):
        k = int(np.argmin(elen))
        errors.append(BoundaryError(f"polygon vertices {k} and {(k + 1) % n} coincide (zero-length edge {k})",
                                    "polygon"))
    for name, what in (("z", "vertices"), ("support", "edges")):
        v = params.get(name)
        if isinstance(v, list) and len(v) != n:
            errors.append(BoundaryError(f"{name} has {len(v)} entries but the polygon has {n} {what}", name))
    supp = params.get("support")
    kinds = supp if isinstance(supp, list) else [supp]
    bad = [k for k in kinds if not (isinstance(k, str) and k in SUPPORT_KINDS)]
    if bad:
        errors.append(BoundaryError(f"support kind {str(bad[0])[:40]} is not one of {list(SUPPORT_KINDS)}", "support"))
    return errors


def _forces_error(f, n: int) -> BoundaryError | None:
    """``forces`` must be one [fx, fy] per polygon vertex (or None)."""
    if f is None:
        return None
    try:
        shape = np.asarray(f, dtype=np.float64).shape
    except (TypeError, ValueError, OverflowError):
        shape = None
    if shape != (n, 2):
        return BoundaryError(f"forces must be one [fx, fy] per polygon vertex: expected shape ({n}, 2), "
                             f"got {shape if shape is not None else 'a ragged list'}", "forces")
    return None


def _creases_error(c, n: int) -> BoundaryError | None:
    """``creases``: None, "corner_diagonals" or pairs of distinct polygon vertex indices."""
    if c is not None and not isinstance(c, str):
        try:
            C = _int_pairs(c)
            if len(C) and (C.min() < 0 or C.max() >= n or np.any(C[:, 0] == C[:, 1])):
                return BoundaryError(f"creases: polygon vertex indices must be distinct and in 0..{n - 1}", "creases")
        except BoundaryError as e:
            return e
    elif isinstance(c, str) and c != "corner_diagonals":
        return BoundaryError(f"creases must be 'corner_diagonals' or a list of [i, j] polygon vertex pairs, "
                             f"got {c[:40]!r}", "creases")
    return None


def _size_error(params: dict, P: np.ndarray) -> BoundaryError | None:
    """A positive edge_length; a polygon whose triangulation stays within MAX_TRIANGLES, that encloses an
    area and whose mesh size (edge_length or target_vertices) is sane."""
    n = len(P)
    h = params.get("edge_length")
    if h is not None and not h > 0:
        return BoundaryError(f"edge_length must be positive, got {h!r}", "edge_length")
    if n - 2 > MAX_TRIANGLES:
        return BoundaryError(f"polygon has {n} vertices; its triangulation would exceed the limit of "
                             f"{MAX_TRIANGLES:,} triangles", "polygon")
    span = float(np.hypot(*np.ptp(P, axis=0)))
    if abs(signed_area(P)) <= 1e-12 * span * span:
        return BoundaryError(f"polygon encloses (almost) no area for a span of {span:.3g} m: its "
                             "vertices are collinear, or it crosses itself", "polygon")
    err = mesh_size_error(P, h, params.get("target_vertices"))
    if err is not None:
        return BoundaryError(err, "edge_length" if h is not None else "target_vertices")
    return None


def boundary_param_errors(params: dict) -> list[BoundaryError]:
    """Checks of BoundaryInput's parameters that need no computation (O(n) in the polygon); see
    :meth:`BoundaryInput.check_params`."""
    P, err = _polygon_array_error(params.get("polygon"))
    if err is not None:
        return [err]
    errors = _edge_and_list_errors(params, P)
    for e in (_forces_error(params.get("forces"), len(P)), _creases_error(params.get("creases"), len(P)),
              _size_error(params, P)):
        if e is not None:
            errors.append(e)
    return errors


@dataclass(frozen=True)
class BoundaryOptions:
    """The BoundaryInput node's parameters: the boundary (or its source file) and the triangulation."""

    polygon: list | None = option(None, type="array", unit="m",
                                  doc="polygon vertices [[x, y], ...], at least 3, not self-intersecting (or give "
                                      "source)")
    z: float | list = option(0.0, type="number_or_array", unit="m",
                             doc="boundary height: one number or one per polygon vertex")
    support: str | list = option("fixed", type="json", choices=SUPPORT_KINDS,
                                 doc="support kind: one of fixed (supported, z fixed), free_z (supported, z free), "
                                     "none (unsupported, z free), or a list with one per polygon edge i = (v_i, v_i+1)")
    forces: list | None = option(None, type="array", unit="N",
                                 doc="2D trusses: force [fx, fy] per polygon vertex; must be in equilibrium")
    edge_length: float | None = option(None, unit="m", min=0.0,
                                       doc="target edge length of the triangulation; default from target_vertices")
    target_vertices: int = option(1000, min=10, max=1_000_000, unit="1",
                                  doc="approximate vertex count when edge_length is not given")
    min_angle_deg: float = option(30.0, min=5.0, max=33.0, unit="deg",
                                  doc="minimum triangle angle (Triangle's quality bound)")
    creases: str | list | None = option(None, type="json",
                                        doc="2D trusses: straight lines the mesh must contain as edge chains, so "
                                            "that the Airy potential can crease (carry a bar) exactly there: "
                                            "\"corner_diagonals\" (every segment between two polygon vertices "
                                            "inside the domain) or [[i, j], ...] polygon vertex pairs; default none")
    source: dict | None = option(None, type="path",
                                 doc="a .3dm or .geojson file (relative to the graph file) giving polygon, z and the "
                                     "edge supports instead of those parameters (docs/rhino.md); z and support keep "
                                     "their values where the file gives none")
    source_layer: str | None = option(None, doc="with source: the .3dm layer of the boundary polyline (default "
                                                "\"Boundary\") or the GeoJSON feature name")


class BoundaryInput(Node):
    type_id = "BoundaryInput"
    version = 5
    doc = """The boundary polygon with heights, support kinds (Fig. 10) and, for 2D trusses, boundary
    forces; plus a quality triangulation of the domain with boundary markers (libigl / Triangle).
    Clockwise polygons are reoriented counter-clockwise (vertex 0 stays first)."""
    outputs = {
        "boundary": Output("Boundary", "the checked boundary (counter-clockwise)"),
        "mesh": Output("TriMesh", "quality triangulation of the planar domain with boundary markers"),
    }
    options = BoundaryOptions

    @classmethod
    def check_params(cls, params: dict) -> list:
        """What needs no computation: the polygon's shape, the lengths of z/support/forces, creases as
        integer pairs in range, edge_length > 0, and the estimated size of the mesh (:func:`mesh_size_error`).
        With ``source`` the polygon comes from a file, read when the node runs."""
        if params.get("source") is not None:
            if params.get("polygon") is not None:
                return [NodeError("give either polygon or source, not both", param="source")]
            return []
        if params.get("polygon") is None:
            return [NodeError("give the boundary as polygon (a list of [x, y] in m) or as source (a .3dm or "
                              ".geojson file)", param="polygon")]
        return [NodeError(str(e), param=e.field) for e in boundary_param_errors(params)]

    def run(self, ctx, opts):
        from .rhino_io import boundary_params_from_source

        polygon, z, support = boundary_params_from_source(opts.source, opts.source_layer, opts.polygon, opts.z,
                                                          opts.support)
        try:
            boundary = make_boundary(polygon, z=z, support=support, forces=opts.forces)
            if opts.edge_length is not None and opts.edge_length <= 0:
                raise BoundaryError("edge_length must be positive", "edge_length")
            info = {}
            mesh = triangulate_domain(boundary, edge_length=opts.edge_length, target_vertices=opts.target_vertices,
                                      min_angle_deg=opts.min_angle_deg, creases=opts.creases, info=info)
        except BoundaryError as e:
            raise NodeError(str(e), param=e.field) from None
        metrics = mesh_summary(mesh)
        metrics.update(info)
        metrics.update({"polygon_vertices": int(len(boundary["polygon"])), "reoriented": boundary["reoriented"],
                        "area_m2": signed_area(boundary["polygon"]), "span_m": boundary["span"]})
        return {"boundary": boundary, "mesh": mesh}, metrics
