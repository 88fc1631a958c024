"""Independent verification of a planarized structure (issue 6): planarity, lumped loads, equilibrium.

This module deliberately shares **no code** with the optimizer in :mod:`nodes.planarize`: it
recomputes everything from the final vertex positions, the faces, the members and the member
axial forces, so that a bug in the optimizer's constraint families cannot hide in its own check.

* :func:`face_planarity` — quads: distance between the two diagonal *lines* divided by the mean
  edge length of the face (the measure of the issue; COMPAS ``mesh_flatness`` uses the same);
  n-gons with n >= 5: largest distance of a vertex to the least-squares plane of the face, over
  the mean edge length; triangles: 0.
* :func:`lumped_loads` — vertical dead load per vertex, N: each face's load ``p * area`` split
  equally among its vertices (area = norm of the vector area, exact for planar faces), each
  member's weight ``w * length`` half to each end; all acting in -z. Plus optional point loads.
* :func:`equilibrium_residuals` — at every vertex, ``sum_e N_e * u_e + P`` with ``u_e`` the unit
  vector from the vertex along member ``e`` and ``N_e`` the axial force (tension positive), so a
  member in tension pulls its end vertices towards each other. Its norm (N) per vertex.
* :func:`load_path` — Maxwell's load-path theorem: Σ_T fℓ − Σ_C |f|ℓ = Σ_i F_i · x_i for the external
  forces F (loads and reactions), split into the tension and compression parts and the load and
  reaction terms.
"""
from __future__ import annotations

import numpy as np

__all__ = ["equilibrium_residuals", "face_planarity", "hausdorff_distance", "load_path", "lumped_loads",
           "polygon_faces"]


def polygon_faces(face_vertices: np.ndarray, face_offsets: np.ndarray) -> list[np.ndarray]:
    """Split flat face storage into a list of index arrays (one per face)."""
    fo = np.asarray(face_offsets, dtype=np.int64)
    fv = np.asarray(face_vertices, dtype=np.int64)
    return [fv[fo[f]:fo[f + 1]] for f in range(len(fo) - 1)]


def face_planarity(V: np.ndarray, face_vertices: np.ndarray, face_offsets: np.ndarray) -> np.ndarray:
    """Planarity per face (dimensionless, 0 = planar); see the module docstring."""
    V = np.asarray(V, dtype=np.float64)
    if V.shape[1] == 2:
        V = np.c_[V, np.zeros(len(V))]
    faces = polygon_faces(face_vertices, face_offsets)
    out = np.zeros(len(faces))
    deg = np.diff(np.asarray(face_offsets))
    # quads, vectorized
    q = np.flatnonzero(deg == 4)
    if len(q):
        Q = np.asarray(face_vertices)[np.asarray(face_offsets)[q][:, None] + np.arange(4)]
        p0, p1, p2, p3 = (V[Q[:, k]] for k in range(4))
        d1, d2 = p2 - p0, p3 - p1
        c = np.cross(d1, d2)
        nc = np.linalg.norm(c, axis=1)
        dist = np.abs(np.einsum("ij,ij->i", c, p1 - p0)) / np.maximum(nc, 1e-300)
        mean_edge = (np.linalg.norm(p1 - p0, axis=1) + np.linalg.norm(p2 - p1, axis=1)
                     + np.linalg.norm(p3 - p2, axis=1) + np.linalg.norm(p0 - p3, axis=1)) / 4.0
        out[q] = dist / mean_edge
    for f in np.flatnonzero(deg >= 5):
        P = V[faces[f]]
        C = P - P.mean(axis=0)
        nrm = np.linalg.svd(C)[2][-1]
        mean_edge = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1).mean()
        out[f] = np.abs(C @ nrm).max() / mean_edge
    return out


def lumped_loads(V: np.ndarray, face_vertices: np.ndarray, face_offsets: np.ndarray, edges: np.ndarray,
                 area_load: float = 0.0, member_weight: float = 0.0, point_loads: np.ndarray | None = None
                 ) -> np.ndarray:
    """Vertex loads (n, 3) in N: ``area_load`` N/m^2 over the faces, ``member_weight`` N/m along the
    members, both in -z, plus ``point_loads`` (n, 3) N if given."""
    V = np.asarray(V, dtype=np.float64)
    if V.shape[1] == 2:
        V = np.c_[V, np.zeros(len(V))]
    n = len(V)
    P = np.zeros((n, 3))
    if area_load != 0.0:
        fo = np.asarray(face_offsets, dtype=np.int64)
        fv = np.asarray(face_vertices, dtype=np.int64)
        deg = np.diff(fo)
        face = np.repeat(np.arange(len(deg)), deg)
        succ = np.arange(len(fv)) + 1
        last = fo[1:] - 1
        succ[last] = fo[:-1]                      # the corner after the last one is the first one
        vec_area = np.zeros((len(deg), 3))
        np.add.at(vec_area, face, 0.5 * np.cross(V[fv], V[fv[succ]]))
        share = area_load * np.linalg.norm(vec_area, axis=1) / deg
        np.subtract.at(P[:, 2], fv, share[face])
    if member_weight != 0.0:
        E = np.asarray(edges, dtype=np.int64)
        L = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
        np.subtract.at(P[:, 2], E[:, 0], 0.5 * member_weight * L)
        np.subtract.at(P[:, 2], E[:, 1], 0.5 * member_weight * L)
    if point_loads is not None:
        P = P + np.asarray(point_loads, dtype=np.float64).reshape(n, 3)
    return P


def equilibrium_residuals(V: np.ndarray, edges: np.ndarray, axial_force: np.ndarray, vertex_load: np.ndarray
                          ) -> np.ndarray:
    """Residual force vector (n, 3) in N at every vertex: sum over members of N_e u_e, plus the load.

    At a supported vertex this is minus the reaction; at a free vertex it must vanish.
    """
    V = np.asarray(V, dtype=np.float64)
    if V.shape[1] == 2:
        V = np.c_[V, np.zeros(len(V))]
    E = np.asarray(edges, dtype=np.int64)
    R = np.array(vertex_load, dtype=np.float64).reshape(len(V), 3).copy()
    d = V[E[:, 1]] - V[E[:, 0]]
    u = d / np.linalg.norm(d, axis=1)[:, None]
    f = np.asarray(axial_force, dtype=np.float64)[:, None] * u
    np.add.at(R, E[:, 0], f)       # tension pulls vertex 0 towards vertex 1
    np.subtract.at(R, E[:, 1], f)
    return R


def load_path(V: np.ndarray, edges: np.ndarray, axial_force: np.ndarray, vertex_load: np.ndarray,
              supported: np.ndarray) -> dict:
    """Maxwell's load-path theorem (the paper's Prop. 1, § 2.1, [Maxwell 1872]; its Scenario 2 rests on it):

        Σ_e f_e ℓ_e = Σ_i F_i · x_i     (f tension positive, F_i the external force at vertex i)

    Derivation: vertex i in equilibrium, Σ_{e=(i,j)} f_e (x_j − x_i)/ℓ_e + F_i = 0; dot with x_i and sum
    over i: each member contributes f_e/ℓ_e ((x_j − x_i)·x_i + (x_i − x_j)·x_j) = −f_e ℓ_e. The right side
    does not depend on the origin when Σ F_i = 0. So Σ|f|ℓ = 2 Σ_T fℓ − Σ F·x: a structure without
    tension has the same Σ|f|ℓ for every layout that carries the same loads to the same reactions.

    The reactions are taken as minus the residual at the ``supported`` vertices (equilibrium_residuals);
    residuals at free vertices are not forces and are reported in ``identity_residual_n_m``. Origin: the
    centroid of the supported vertices, so that with vertical loads ``load_term_n_m`` = −Σ P·(x − x₀)
    = Σ w (z − z₀) is the loads times their height above the supports and ``reaction_term_n_m`` =
    −Σ R·(x − x₀) is the reactions' part (the thrust: positive when they push inwards).
    Returns N·m: tension_fl_n_m (Σ_T fℓ ≥ 0), compression_fl_n_m (Σ_C |f|ℓ ≥ 0), sum_abs_fl_n_m, load_term_n_m,
    reaction_term_n_m and identity_residual_n_m = Σ|f|ℓ − (2 Σ_T fℓ + load_term + reaction_term)."""
    V = np.asarray(V, dtype=np.float64)
    if V.shape[1] == 2:
        V = np.c_[V, np.zeros(len(V))]
    E = np.asarray(edges, dtype=np.int64)
    f = np.asarray(axial_force, dtype=np.float64)
    P = np.asarray(vertex_load, dtype=np.float64).reshape(len(V), 3)
    sup = np.asarray(supported, dtype=bool)
    L = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    R = np.zeros_like(P)
    R[sup] = -equilibrium_residuals(V, E, f, P)[sup]  # reactions
    x0 = V[sup].mean(axis=0) if sup.any() else V.mean(axis=0)
    X = V - x0
    fl = f * L
    T = float(fl[f > 0].sum())
    C = float(-fl[f < 0].sum())
    load_term = float(-np.einsum("ij,ij->", P, X))
    reaction_term = float(-np.einsum("ij,ij->", R, X))
    return {"tension_fl_n_m": T, "compression_fl_n_m": C, "sum_abs_fl_n_m": T + C, "load_term_n_m": load_term,
            "reaction_term_n_m": reaction_term,
            "identity_residual_n_m": (T + C) - (2.0 * T + load_term + reaction_term)}


def hausdorff_distance(VA: np.ndarray, FA: np.ndarray, VB: np.ndarray, FB: np.ndarray, samples: int = 20000) -> float:
    """Symmetric Hausdorff distance (m) between two triangle meshes, with pymeshlab's distance filter
    (``get_hausdorff_distance``: vertices and face samples of one mesh against the other, both ways)."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(VA, dtype=np.float64), np.asarray(FA, dtype=np.int32)))
    ms.add_mesh(pymeshlab.Mesh(np.asarray(VB, dtype=np.float64), np.asarray(FB, dtype=np.int32)))
    big = pymeshlab.PercentageValue(100.0)
    d = 0.0
    for a, b in ((0, 1), (1, 0)):
        r = ms.get_hausdorff_distance(sampledmesh=a, targetmesh=b, samplevert=True, sampleface=True,
                                      samplenum=int(samples), maxdist=big)
        d = max(d, float(r["max"]))
    return d
