"""Small triangle-mesh helpers: edges, adjacency, k-rings, boundary edges, vertex areas (Equ. (16))."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["adjacency", "boundary_edges", "edges", "face_areas", "polygon_areas", "ring_matrix", "vertex_areas"]


def edges(F: np.ndarray) -> np.ndarray:
    """Unique undirected edges (m, 2), each sorted (i < j), in lexicographic order."""
    F = np.asarray(F, dtype=np.int64)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    E.sort(axis=1)
    return np.unique(E, axis=0)


def adjacency(F: np.ndarray, n: int | None = None) -> sp.csr_matrix:
    """Symmetric 0/1 vertex adjacency (n, n) without the diagonal."""
    E = edges(F)
    n = int(np.max(F)) + 1 if n is None else n
    A = sp.coo_matrix((np.ones(2 * len(E)), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n))
    A = A.tocsr()
    A.data[:] = 1.0
    return A


def ring_matrix(F: np.ndarray, k: int, n: int | None = None) -> sp.csr_matrix:
    """0/1 matrix whose row v marks the k-ring of v (v itself included)."""
    A = adjacency(F, n)
    n = A.shape[0]
    A1 = (A + sp.identity(n, format="csr")).tocsr()
    R = sp.identity(n, format="csr")
    for _ in range(k):
        R = (R @ A1).tocsr()
        R.data[:] = 1.0
    return R


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Triangle areas; V may be (n,2) or (n,3). For (n,2), signed (positive for counter-clockwise)."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    if V.shape[1] == 2:
        u, w = b - a, c - a
        return 0.5 * (u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0])
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def polygon_areas(V, face_vertices, face_offsets) -> np.ndarray:
    """Area of each face of a polygon mesh in flat storage (m^2 for V in m): norm of the vector area
    1/2 sum v_k x v_{k+1} (planar or not; V (n,3))."""
    fv = np.asarray(face_vertices, dtype=np.int64)
    fo = np.asarray(face_offsets, dtype=np.int64)
    nf = len(fo) - 1
    if nf <= 0:
        return np.zeros(0)
    sizes = np.diff(fo)
    face_of = np.repeat(np.arange(nf), sizes)
    pos = np.arange(len(fv)) - fo[face_of]
    nxt = fo[face_of] + (pos + 1) % sizes[face_of]
    cr = np.cross(V[fv], V[fv[nxt]])
    va = np.zeros((nf, 3))
    np.add.at(va, face_of, cr)
    return 0.5 * np.linalg.norm(va, axis=1)


def vertex_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area of influence A(v) of each vertex: one third of the area of its vertex star (Equ. (16))."""
    fa = np.abs(face_areas(V, F)) / 3.0
    n = len(V)
    return np.bincount(np.asarray(F).ravel(), weights=np.repeat(fa, 3), minlength=n)


def boundary_edges(F: np.ndarray) -> np.ndarray:
    """Directed boundary edges (k, 2) (a, b) with the mesh to the left for counter-clockwise faces."""
    F = np.asarray(F, dtype=np.int64)
    H = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = H.min(1) * (H.max() + 1) + H.max(1)
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    return H[cnt[inv] == 1]
