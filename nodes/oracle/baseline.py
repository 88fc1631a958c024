"""Baseline meshes for the paper's Fig. 12 effectiveness comparison ("mesh B").

Kilian et al. 2017, Fig. 12: "Mesh A is optimized according to section 4.1, while mesh B is computed by
minimizing a fairness energy and subsequent quad meshing." Mesh B has the same boundary, heights and
supports as A but knows nothing about the stress field:

* :func:`fair_surface`: the surface z = s(x, y) on the same planform triangulation (TriMesh) that minimizes
  the thin-plate energy

      E(s) = integral over the planform of  s_xx^2 + 2 s_xy^2 + s_yy^2  dx dy,

  discretized by the mixed-FEM Hessian energy of Stein, Grinspun, Wardetzky, Jacobson 2018
  (``igl.hessian_energy``; its natural boundary conditions suit unsupported edges, where s is free), with
  s fixed to the boundary heights on the supported vertices. A flat boundary gives a flat minimizer, so
  the rise is prescribed by one linear constraint: the area-weighted mean height over the planform
  (``mean_height``, e.g. that of A's design surface), or the height at one point (``apex``). With the
  mean-height constraint the minimizer is, by the Lagrange condition Q s = lambda a, the discrete
  deflection of a plate under a uniform load: a smooth dome or vault with the same volume under it as A;
* :func:`grid_quad_mesh`: a regular square grid in the xy-plane at ``angle_deg`` (it follows neither
  the stress field nor the curvature), clipped to the boundary polygon with the quad extraction's own
  code (:func:`nodes.quad.extract.extract_quad_mesh`, fed the linear parametrization
  uv = R(-angle) (xy - origin) / edge_length in place of a seamless field-aligned one), so boundary cells
  are polygons, polygon corners are vertices and the PolyMesh fields (``boundary_vertex``,
  ``vertex_support``, ``polygon_corner``) follow the same contract as QuadExtract's; lifted onto the
  fair surface;
* :func:`remeshed_quad_mesh`: the other classic route, isotropic remeshing of the planform (pymeshlab's
  explicit remeshing at the target edge length, boundary and polygon corners kept) and pairing of the
  triangles into quads (pymeshlab's quad-dominant pairing); a quad-dominant mesh with irregular vertices that
  follows nothing; lifted onto the fair surface;
* :func:`curvature_quad_mesh`: the route to planar-quad meshes of a given surface (Liu et al. 2006: principal
  curvature lines are conjugate, so quads along them are nearly planar): the fair surface's principal
  curvature directions (``igl.principal_curvature``) smoothed into a cross field and meshed by the same
  QuadExtract as mesh A (:func:`nodes.quad.crossfield.cross_field`, :func:`nodes.quad.quadmesh.quad_extract`);
  it follows the fair surface's curvature, not A's stresses (the bench measures how far the two differ).

All three cut the *fixed corner ears* (:func:`cut_fixed_corner_ears`): a face of more than three vertices that
contains a polygon corner c between two face neighbours a, b with fixed heights (support ``fixed``) has
three fixed, non-collinear points a, c, b, so its plane is prescribed; a planar face then forces every other
vertex of it onto that plane (for a flat boundary: an interior vertex down to the ground), which the
planarization cannot do without pulling the neighbourhood down or leaving the face non-planar (measured: the
only faces left at 0.6-1.4 % planarity in the bench's B meshes were these corner quads). The face is split
into the triangle (a, c, b) and the rest, which is how QuadExtract's meshes A meet such corners (a triangle
with three supported vertices at the corner).

:func:`bilaplacian_energy` is an independent fairness measure (cotangent Laplacian, interior rows) used to
check that the fair surface is fairer than perturbed ones.
"""
from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from nodes.geometry.mesh import vertex_areas
from nodes.quad import metrics as QM
from nodes.quad.extract import extract_quad_mesh
from nodes.records import SUPPORT_FIXED, SUPPORT_NONE

__all__ = ["bilaplacian_energy", "boundary_attributes", "curvature_quad_mesh", "cut_fixed_corner_ears", "fair_surface",
           "grid_quad_mesh", "planform_mean_height", "remeshed_quad_mesh", "thin_plate_energy", "thin_plate_matrix"]


def _planform(V: np.ndarray) -> np.ndarray:
    V = np.asarray(V, dtype=np.float64)
    return np.ascontiguousarray(np.c_[V[:, :2], np.zeros(len(V))])


def thin_plate_matrix(V: np.ndarray, F: np.ndarray) -> sp.csc_matrix:
    """Q (n,n), 1/m^2: s^T Q s = integral of |Hessian s|^2 dx dy over the planform (dimensionless for s in m).
    Mixed-FEM Hessian energy on the xy-projection of (V, F) (``igl.hessian_energy``); affine s has zero energy."""
    return sp.csc_matrix(igl.hessian_energy(_planform(V), np.ascontiguousarray(F, dtype=np.int64)))


def thin_plate_energy(V: np.ndarray, F: np.ndarray, z: np.ndarray | None = None) -> float:
    """The thin-plate energy integral of s_xx^2 + 2 s_xy^2 + s_yy^2 over the planform of z (default V[:, 2])."""
    z = np.asarray(V, dtype=np.float64)[:, 2] if z is None else np.asarray(z, dtype=np.float64)
    return float(z @ (thin_plate_matrix(V, F) @ z))


def bilaplacian_energy(V: np.ndarray, F: np.ndarray, z: np.ndarray, interior: np.ndarray) -> float:
    """Independent fairness measure: sum over interior vertices of A_i (Delta z)_i^2 with the cotangent
    Laplacian and Voronoi areas A_i of the planform (integral of (s_xx + s_yy)^2 over the interior)."""
    P = _planform(V)
    Fi = np.ascontiguousarray(F, dtype=np.int64)
    Lc = igl.cotmatrix(P, Fi)
    Md = igl.massmatrix(P, Fi, igl.MASSMATRIX_TYPE_VORONOI).diagonal()
    lap = (Lc @ np.asarray(z, dtype=np.float64)) / Md
    idx = np.flatnonzero(interior)
    return float(np.sum(Md[idx] * lap[idx] ** 2))


def planform_mean_height(V: np.ndarray, F: np.ndarray, z: np.ndarray | None = None) -> float:
    """Area-weighted mean of z over the planform (m): volume under the surface / plan area."""
    a = vertex_areas(np.asarray(V, dtype=np.float64)[:, :2], np.asarray(F, dtype=np.int64))
    z = np.asarray(V, dtype=np.float64)[:, 2] if z is None else np.asarray(z, dtype=np.float64)
    return float(a @ z / a.sum())


def fair_surface(mesh: dict, *, mean_height: float | None = None, apex=None, support_z=None) -> dict:
    """The thin-plate-fair surface over the TriMesh ``mesh`` (module doc).

    Fixed: s = ``support_z`` (default the TriMesh's z, i.e. the boundary heights) at every supported
    vertex (``vertex_support`` fixed or free_z); unsupported boundary vertices and the interior are free.
    Rise (at most one): ``mean_height`` (m) prescribes the area-weighted planform mean of s
    (:func:`planform_mean_height`); ``apex`` = (x, y, z) prescribes s = z at the vertex nearest to (x, y).
    Neither: the fair interpolation of the boundary heights (flat for a flat boundary).

    Returns a copy of ``mesh`` (TriMesh fields) with V[:, 2] = s and the extra fields
    ``thin_plate_energy`` (the minimized energy, dimensionless), ``mean_height`` (m), ``apex_height`` (m, max s),
    ``lagrange_multiplier`` of the rise constraint (0 without one).
    """
    if mean_height is not None and apex is not None:
        raise ValueError("give mean_height or apex, not both")
    V = np.asarray(mesh["V"], dtype=np.float64)
    F = np.asarray(mesh["F"], dtype=np.int64)
    n = len(V)
    support = np.asarray(mesh["vertex_support"], dtype=np.int64)
    known = support > SUPPORT_NONE
    if not known.any():
        raise ValueError("fair_surface needs at least one supported boundary vertex (support fixed or free_z)")
    zk = np.asarray(V[:, 2] if support_z is None else support_z, dtype=np.float64)
    if zk.shape != (n,):
        raise ValueError(f"support_z must have one height per vertex ({n}), got {zk.shape}")
    Q = thin_plate_matrix(V, F)
    k, f = np.flatnonzero(known), np.flatnonzero(~known)
    s = V[:, 2].copy()
    s[k] = zk[k]
    Qff = Q[f][:, f]
    rhs = -(Q[f][:, k] @ s[k])
    c = None
    if mean_height is not None:
        c = vertex_areas(V[:, :2], F)
        c = c / c.sum()
        h = float(mean_height)
    elif apex is not None:
        ax, ay, az = (float(t) for t in apex)
        i = int(np.argmin((V[:, 0] - ax) ** 2 + (V[:, 1] - ay) ** 2))
        if known[i]:
            raise ValueError("the apex point is nearest to a supported vertex, whose height is fixed")
        c = np.zeros(n)
        c[i] = 1.0
        h = az
    lam = 0.0
    if c is None:
        s[f] = spla.splu(sp.csc_matrix(Qff)).solve(rhs) if len(f) else s[f]
    else:
        # KKT system of min s^T Q s subject to c^T s = h (s fixed on the supports): [Qff c_f; c_f^T 0]
        cf = c[f]
        K = sp.bmat([[Qff, sp.csc_matrix(cf[:, None])], [sp.csc_matrix(cf[None, :]), None]], format="csc")
        b = np.r_[rhs, h - c[k] @ s[k]]
        x = spla.splu(K).solve(b)
        s[f], lam = x[:-1], float(x[-1])
    out = {key: (val.copy() if isinstance(val, np.ndarray) else val) for key, val in mesh.items()}
    out["V"] = np.c_[V[:, :2], s]
    out["thin_plate_energy"] = float(s @ (Q @ s))
    out["mean_height"] = planform_mean_height(V, F, s)
    out["apex_height"] = float(s.max())
    out["lagrange_multiplier"] = lam
    return out


def grid_quad_mesh(surface: dict, boundary: dict, edge_length: float, *, angle_deg: float = 0.0, origin=None,
                   min_cell_area: float = 0.25, snap_distance: float = 0.4, cut_corner_ears: bool = True) -> dict:
    """A regular square grid of spacing ``edge_length`` (m), rotated by ``angle_deg`` (deg, counter-clockwise)
    about ``origin`` (default: polygon vertex 0, so a grid line runs through that corner), clipped to the
    Boundary polygon and lifted onto ``surface`` (a TriMesh-like dict whose V[:, 2] is the surface, e.g. from
    :func:`fair_surface`). Returns a PolyMesh record (same fields as QuadExtract's core ones: V,
    face_vertices, face_offsets, boundary_vertex, vertex_support, planarity; extras polygon_corner,
    vertex_edge, edge_length, angle_deg, n_merged_cells, n_snapped_vertices, n_corner_ears).
    ``cut_corner_ears``: split faces at polygon corners between two fixed-height neighbours
    (:func:`cut_fixed_corner_ears`, module doc).

    Clipping, boundary-cell polygons and the snapping/merging of sliver cells are the quad extraction's
    (:func:`nodes.quad.extract.extract_quad_mesh`) applied to the linear parametrization
    uv = R(-angle) (xy - origin) / edge_length on the uncut triangle mesh."""
    ell = float(edge_length)
    if not ell > 0:
        raise ValueError("edge_length must be positive")
    V = np.asarray(surface["V"], dtype=np.float64)
    F = np.asarray(surface["F"], dtype=np.int64)
    P = np.asarray(boundary["polygon"], dtype=np.float64)
    o = P[0] if origin is None else np.asarray(origin, dtype=np.float64)
    t = np.radians(float(angle_deg))
    R = np.array([[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]])   # R(-angle): world -> grid axes
    uv = ((V[:, :2] - o) @ R.T) / ell
    mesh = extract_quad_mesh(V, F, F, np.arange(len(V)), uv, P, ell, boundary.get("support"),
                             min_cell_area=min_cell_area, snap_distance=snap_distance)
    for key in ("time_isolines_s", "time_polygonize_s", "time_mesh_s", "n_segments"):
        mesh.pop(key, None)
    _finish_corner_ears(mesh, cut_corner_ears, always=True)
    mesh["edge_length"] = ell
    mesh["angle_deg"] = float(angle_deg)
    return mesh


def cut_fixed_corner_ears(face_vertices: np.ndarray, face_offsets: np.ndarray, vertex_support: np.ndarray,
                          polygon_corner: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Split off the ear (a, c, b) of every face of more than three vertices whose polygon-corner vertex c
    (``polygon_corner`` >= 0) has two face neighbours a, b with ``vertex_support`` == fixed (module doc).
    Orientation is kept (a, c, b in the face's order; the rest keeps its order). The untouched faces keep
    their order; the split faces and then the ears follow them. Returns (face_vertices, face_offsets, number of
    ears cut). Loops only over the polygon corners (a handful)."""
    fv = np.asarray(face_vertices, dtype=np.int64)
    fo = np.asarray(face_offsets, dtype=np.int64)
    vs = np.asarray(vertex_support)
    pc = np.asarray(polygon_corner)
    deg = np.diff(fo)
    face_of = np.repeat(np.arange(len(deg)), deg)
    pos = np.arange(len(fv)) - fo[face_of]
    slots = np.flatnonzero((pc[fv] >= 0) & (deg[face_of] > 3))
    nxt = fv[fo[face_of[slots]] + (pos[slots] + 1) % deg[face_of[slots]]]
    prv = fv[fo[face_of[slots]] + (pos[slots] - 1) % deg[face_of[slots]]]
    slots = slots[(vs[nxt] == SUPPORT_FIXED) & (vs[prv] == SUPPORT_FIXED)]
    if not len(slots):
        return fv.copy(), fo.copy(), 0
    touched = np.unique(face_of[slots])
    faces = {int(f): fv[fo[f]:fo[f + 1]] for f in touched}   # only the faces at cut corners
    ears = []
    for k in slots:                       # one per cut polygon corner
        f = int(face_of[k])
        q = np.roll(faces[f], -int(np.flatnonzero(faces[f] == fv[k])[0]))   # c first: (c, b, ..., a)
        if len(q) <= 3:                   # a second corner of the same face already reduced it
            continue
        ears.append(q[[-1, 0, 1]])        # (a, c, b)
        faces[f] = q[1:]                  # (b, ..., a)
    keep = ~np.isin(np.arange(len(deg)), touched)
    rest = [faces[int(f)] for f in touched]
    sizes = np.r_[deg[keep], [len(f) for f in rest], np.full(len(ears), 3)].astype(np.int64)
    out_fv = np.concatenate([fv[keep[face_of]]] + rest + ears).astype(np.int64)
    return out_fv, np.r_[0, np.cumsum(sizes)].astype(np.int64), len(ears)


def curvature_quad_mesh(surface: dict, boundary: dict, edge_length: float, *, radius: int = 5,
                        cut_corner_ears: bool = True, **quad_kw) -> tuple[dict, dict]:
    """Quad mesh along the principal curvature lines of ``surface`` (TriMesh-like, V[:, 2] the surface, e.g.
    :func:`fair_surface`) at ``edge_length`` (m): principal directions by ``igl.principal_curvature`` (k-ring
    ``radius``, in mean edge lengths), the cross field of :func:`nodes.quad.crossfield.cross_field` (its
    anisotropy weight from |kappa1 - kappa2|, so near-umbilic regions follow their neighbours), then
    :func:`nodes.quad.quadmesh.quad_extract` (``quad_kw``: further fields of its QuadExtractOptions) on the
    Boundary. Returns (PolyMesh record with the extra ``n_corner_ears``, the cross field record). When ears were
    cut, QuadExtract's per-face ``interior_face`` and ``corner_angle_deg`` are dropped (planarity, is_quad,
    flipped, n_sides recomputed)."""
    from nodes.quad.crossfield import cross_field
    from nodes.quad.quadmesh import QuadExtractOptions, quad_extract

    V = np.ascontiguousarray(surface["V"], dtype=np.float64)
    F = np.ascontiguousarray(surface["F"], dtype=np.int64)
    pd1, _, k1, k2, _ = igl.principal_curvature(V, F, int(radius))
    cr = cross_field(V, F, pd1, k1, k2, surface.get("boundary_vertex"))
    mesh, _ = quad_extract(cr, boundary, QuadExtractOptions(edge_length=float(edge_length), **quad_kw))
    mesh = dict(mesh)
    _finish_corner_ears(mesh, cut_corner_ears, always=False)
    return mesh, cr


def _finish_corner_ears(mesh: dict, cut_corner_ears: bool, always: bool) -> None:
    """In place: cut the fixed corner ears of a PolyMesh (if asked) and recompute its per-face fields
    (``always``: even when nothing was cut). Per-face fields of QuadExtract that a split made stale go."""
    mesh["vertex_support"] = np.asarray(mesh["vertex_support"], dtype=np.int8)
    mesh["n_corner_ears"] = 0
    if cut_corner_ears:
        mesh["face_vertices"], mesh["face_offsets"], mesh["n_corner_ears"] = cut_fixed_corner_ears(
            mesh["face_vertices"], mesh["face_offsets"], mesh["vertex_support"], mesh["polygon_corner"])
    if always or cut_corner_ears:
        Vq, fv, fo = mesh["V"], mesh["face_vertices"], mesh["face_offsets"]
        mesh.update({"planarity": QM.planarity(Vq, fv, fo), "is_quad": np.diff(fo) == 4,
                     "flipped": QM.flipped_faces(Vq, fv, fo)})
        if not always:
            mesh["n_sides"] = np.diff(fo)
    if mesh["n_corner_ears"]:
        for key in ("interior_face", "corner_angle_deg"):
            mesh.pop(key, None)


def boundary_attributes(XY: np.ndarray, boundary: dict, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PolyMesh boundary fields of points XY (n,2): (boundary_vertex (n,) bool: within ``tol`` (m) of a polygon
    edge; vertex_support (n,) int8: the edge's support code, a polygon corner the stronger of its two edges, -1
    inside; polygon_corner (n,) int64: polygon vertex index of the point at a corner, else -1)."""
    P = np.asarray(boundary["polygon"], dtype=np.float64)
    k = len(P)
    code = np.asarray(boundary["support"], dtype=np.int8)
    A, AB = P, np.roll(P, -1, axis=0) - P
    t = np.clip(np.einsum("vkj,kj->vk", XY[:, None, :] - A[None], AB) / np.sum(AB * AB, 1), 0.0, 1.0)
    dist = np.linalg.norm(XY[:, None, :] - (A[None] + t[..., None] * AB[None]), axis=2)
    e = np.argmin(dist, axis=1)
    on = dist[np.arange(len(XY)), e] < tol
    vs = np.full(len(XY), -1, np.int8)
    vs[on] = code[e[on]]
    pc = np.full(len(XY), -1, np.int64)
    dc = np.linalg.norm(XY[:, None, :] - P[None], axis=2)
    near = np.argmin(dc, axis=0)
    hit = dc[near, np.arange(k)] < tol
    pc[near[hit]] = np.flatnonzero(hit)
    c = pc >= 0
    vs[c] = np.maximum(code[pc[c]], code[(pc[c] - 1) % k])
    return on | c, vs, pc


def remeshed_quad_mesh(surface: dict, boundary: dict, edge_length: float, *, iterations: int = 10,
                       feature_deg: float = 30.0, cut_corner_ears: bool = True) -> dict:
    """Isotropic remeshing of the planform of ``surface`` (TriMesh-like, V[:, 2] the surface) at ``edge_length``
    (m) and triangle pairing into a quad-dominant mesh (pymeshlab ``meshing_isotropic_explicit_remeshing``,
    ``meshing_tri_to_quad_dominant``), lifted onto the surface. Boundary vertices stay on the polygon (planar
    remeshing; polygon corners the remeshing cut off get their nearest boundary vertex moved onto them; the rare
    non-convex quads of the pairing are split into two triangles). Returns a PolyMesh record (fields as
    :func:`grid_quad_mesh`; faces are quads and triangles, counter-clockwise seen from +z).
    ``cut_corner_ears``: as in :func:`grid_quad_mesh`."""
    import pymeshlab

    from nodes.quad.extract import lift_to_surface

    ell = float(edge_length)
    V = np.asarray(surface["V"], dtype=np.float64)
    F = np.asarray(surface["F"], dtype=np.int64)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=_planform(V), face_matrix=F.astype(np.int32)))
    ms.meshing_isotropic_explicit_remeshing(iterations=int(iterations), targetlen=pymeshlab.PureValue(ell),
                                            featuredeg=float(feature_deg), checksurfdist=False, reprojectflag=True)
    ms.meshing_tri_to_quad_dominant(level=0)
    m = ms.current_mesh()
    XY = np.asarray(m.vertex_matrix(), dtype=np.float64)[:, :2]
    faces = [np.asarray(f, dtype=np.int64) for f in m.polygonal_face_list()]
    used = np.zeros(len(XY), bool)
    for f in faces:
        used[f] = True
    remap = np.cumsum(used) - 1
    XY = XY[used]
    sizes = np.array([len(f) for f in faces], dtype=np.int64)
    fo = np.r_[0, np.cumsum(sizes)].astype(np.int64)
    fv = remap[np.concatenate(faces)].astype(np.int64)
    # counter-clockwise seen from +z
    Vq = np.c_[XY, np.zeros(len(XY))]
    cw = QM.signed_areas_xy(Vq, fv, fo) < 0
    for f in np.flatnonzero(cw):
        fv[fo[f]:fo[f + 1]] = fv[fo[f]:fo[f + 1]][::-1]
    # non-convex quads (rare, from the pairing) are split into two triangles along the diagonal at the reflex corner
    bad = np.flatnonzero(QM.flipped_faces(Vq, fv, fo) & (sizes == 4))
    if len(bad):
        keep = np.setdiff1d(np.arange(len(sizes)), bad)
        new_faces = [fv[fo[f]:fo[f + 1]] for f in keep]
        for f in bad:
            q = fv[fo[f]:fo[f + 1]]
            p = XY[q]
            turn = np.cross(p - p[np.r_[3, 0, 1, 2]], p[np.r_[1, 2, 3, 0]] - p)
            r = int(np.argmin(turn))                       # the reflex corner
            a = np.roll(q, -r)
            new_faces += [a[[0, 1, 2]], a[[0, 2, 3]]]
        sizes = np.array([len(f) for f in new_faces], dtype=np.int64)
        fo = np.r_[0, np.cumsum(sizes)].astype(np.int64)
        fv = np.concatenate(new_faces).astype(np.int64)
    # polygon corners the remeshing cut off: move the nearest boundary vertex onto the corner
    P = np.asarray(boundary["polygon"], dtype=np.float64)
    on, _, pc = boundary_attributes(XY, boundary, 1e-6 * ell)
    for c in np.setdiff1d(np.arange(len(P)), pc[pc >= 0]):
        cand = np.flatnonzero(on)
        XY[cand[np.argmin(np.linalg.norm(XY[cand] - P[c], axis=1))]] = P[c]
    z, _ = lift_to_surface(V, F, XY)
    on, vs, pc = boundary_attributes(XY, boundary, 1e-6 * ell)
    n_ears = 0
    if cut_corner_ears:
        fv, fo, n_ears = cut_fixed_corner_ears(fv, fo, vs, pc)
    Vq = np.c_[XY, z]
    return {"V": Vq, "face_vertices": fv, "face_offsets": fo, "boundary_vertex": on, "vertex_support": vs,
            "polygon_corner": pc, "planarity": QM.planarity(Vq, fv, fo), "is_quad": np.diff(fo) == 4,
            "flipped": QM.flipped_faces(Vq, fv, fo), "edge_length": ell, "n_corner_ears": n_ears}
