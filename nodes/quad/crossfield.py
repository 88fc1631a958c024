"""Smooth 4-fold direction fields per face from per-vertex principal directions (paper section 3.3
step 2, section 2.3 step 3: the cross field that MIQ [Bommes et al. 2009] follows).

Conventions. Faces carry the orthonormal frames (B1, B2, N) of ``igl.local_basis`` on the lifted
surface (x, y, s). A cross is stored as the complex number w = exp(4 i theta), theta the angle of
one of its four arms in the face frame, so the four arms are the same w. Across an interior edge
e shared by faces f and g the discrete Levi-Civita transport keeps the angle to e:
theta_g = theta_f + (alpha_g - alpha_f), alpha the angle of e in each frame, i.e.
w_g = rho_fg w_f with rho_fg = exp(4 i (alpha_g - alpha_f)).

Smoothing (one complex sparse solve), minimizing

    E(w) = sum_{interior edges} |w_g - rho_fg w_f|^2 + lambda sum_f c_f |w_f - w0_f|^2

with w0 the per-face average of the vertex crosses and c_f = coherence_f * anisotropy_f in [0, 1]
(coherence: |mean exp(4 i theta_v)| over the face's vertices; anisotropy: |sigma1 - sigma2| over
its median, clipped to 1, so near-isotropic zones are interpolated from their surroundings).
lambda (``smoothing``) is dimensionless: the data term per face against the smoothness term per
edge; the field is averaged over about 1/sqrt(lambda) faces (lambda = 0.05: ~4-5 faces).
"""
from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp

from nodegraph.options import option
from nodes.solver.linalg import make_backend

__all__ = [
    "CrossFieldOptions",
    "cross_field",
    "face_frames",
    "interior_edges",
    "signed_vertex_index",
    "smooth_cross_field",
    "vertex_to_face_cross",
    "wrap",
]


def wrap(a):
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def face_frames(V: np.ndarray, F: np.ndarray):
    B1, B2, N = igl.local_basis(np.ascontiguousarray(V, float), np.ascontiguousarray(F, np.int64))
    return B1, B2, N


def interior_edges(V, F, B1, B2):
    """Interior edges once each: (f, k, g, j, alpha_f, alpha_g), edge k of f = (F[f,k], F[f,k+1])
    is edge j of g; alpha = angle of the edge vector F[f,k] -> F[f,k+1] in each face's frame."""
    TT, TTi = igl.triangle_triangle_adjacency(F)
    f, k = np.nonzero((TT >= 0) & (TT > np.arange(len(F))[:, None]))
    g, j = TT[f, k], TTi[f, k]
    e = V[F[f, (k + 1) % 3]] - V[F[f, k]]
    af = np.arctan2(np.sum(e * B2[f], 1), np.sum(e * B1[f], 1))
    ag = np.arctan2(np.sum(e * B2[g], 1), np.sum(e * B1[g], 1))
    return f, k, g, j, af, ag, TT, TTi


def vertex_to_face_cross(F, B1, B2, dir1):
    """Per-face cross w0 = mean over the corners of exp(4 i theta_v) (unit), and its coherence |mean|."""
    d = dir1[F]  # (nf,3,3)
    th = np.arctan2(np.einsum("fcj,fj->fc", d, B2), np.einsum("fcj,fj->fc", d, B1))
    m = np.exp(4j * th).mean(axis=1)
    coh = np.abs(m)
    w0 = np.where(coh > 1e-12, m / np.maximum(coh, 1e-300), 1.0)
    return w0, coh


def smooth_cross_field(V, F, dir1, smoothing=0.05, face_weight=None, align_boundary=False,
                       boundary_weight=100.0):
    """Solve the smoothing problem of the module doc; returns (theta (nf,), B1, B2, N, info).

    align_boundary: faces with a boundary edge are pulled (weight ``boundary_weight`` instead of
    lambda c_f) to the cross containing that edge's direction."""
    V = np.ascontiguousarray(V, float)
    F = np.ascontiguousarray(F, np.int64)
    nf = len(F)
    B1, B2, N = face_frames(V, F)
    f, k, g, j, af, ag, TT, TTi = interior_edges(V, F, B1, B2)
    w0, coh = vertex_to_face_cross(F, B1, B2, dir1)
    c = coh if face_weight is None else coh * np.clip(face_weight, 0.0, 1.0)
    rho = np.exp(4j * (ag - af))
    ne = len(f)
    rows = np.r_[np.arange(ne), np.arange(ne)]
    D = sp.csr_matrix((np.r_[np.ones(ne), -rho], (rows, np.r_[g, f])), shape=(ne, nf))
    data_w = smoothing * c
    target = w0.copy()
    if align_boundary:
        bf, bk = np.nonzero(TT < 0)
        e = V[F[bf, (bk + 1) % 3]] - V[F[bf, bk]]
        ab = np.arctan2(np.sum(e * B2[bf], 1), np.sum(e * B1[bf], 1))
        wb = np.exp(4j * ab)
        # a face with two boundary edges (a corner) averages them
        acc = np.zeros(nf, complex)
        np.add.at(acc, bf, wb)
        on = np.abs(acc) > 1e-9
        target[on] = acc[on] / np.abs(acc[on])
        data_w = data_w.copy()
        data_w[on] = boundary_weight
    if not np.any(data_w > 0):
        raise ValueError("cross field: no face carries a direction (all weights zero)")
    A = (D.conj().T @ D + sp.diags(data_w)).tocsc()
    b = data_w * target
    # Hermitian positive definite: solve the real SPD form [[Ar, -Ai], [Ai, Ar]] [wr; wi] = [br; bi]
    Ar, Ai = A.real, A.imag
    A2 = sp.bmat([[Ar, -Ai], [Ai, Ar]], format="csc")
    backend = make_backend("auto")
    backend.factorize(A2)
    x = backend.solve(np.r_[b.real, b.imag])
    w = x[:nf] + 1j * x[nf:]
    mag = np.abs(w)
    theta = np.angle(np.where(mag > 1e-14, w, w0)) / 4.0
    info = {"w_magnitude_min": float(mag.min()), "n_interior_edges": int(ne),
            "edges": (f, k, g, j, af, ag), "TT": TT, "TTi": TTi, "coherence": coh}
    return theta, B1, B2, N, info


def signed_vertex_index(V, F, theta, edges, boundary_vertex):
    """Signed index of the cross field at every vertex, in quarter turns (+1: valence 3, -1: 5).

    k_v = (sum of the transported jumps of 4 theta across the edges around v, each wrapped to
    (-pi, pi], counter-clockwise, + 4 * angle defect_v) / 2 pi. The angle-defect term is the
    holonomy of the edge transport around v. Boundary vertices get 0."""
    f, k, g, _, af, ag = edges
    a, b = F[f, k], F[f, (k + 1) % 3]
    jump = wrap(4 * theta[g] - 4 * theta[f] - 4 * (ag - af))  # from f into g
    nv = len(V)
    # crossing edge (a -> b of f) counter-clockwise around b goes f -> g, around a goes g -> f
    s = np.bincount(b, jump, nv) - np.bincount(a, jump, nv)
    ang = np.zeros(nv)
    for c in range(3):
        p, q, r = F[:, c], F[:, (c + 1) % 3], F[:, (c + 2) % 3]
        u, w = V[q] - V[p], V[r] - V[p]
        cosang = np.sum(u * w, 1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
        ang += np.bincount(p, np.arccos(np.clip(cosang, -1, 1)), nv)
    defect = 2 * np.pi - ang
    kv = np.rint((s + 4 * defect) / (2 * np.pi)).astype(np.int64)
    kv[np.asarray(boundary_vertex, bool)] = 0
    return kv


@dataclass(frozen=True)
class CrossFieldOptions:
    """Settings of :func:`cross_field` (the CrossField node's parameters)."""

    smoothing: float = option(0.05, min=1e-6, max=1e6, unit="1",
                              doc="lambda: weight of the per-face data term against the per-edge smoothness term "
                                  "(dimensionless); the field is averaged over about 1/sqrt(lambda) faces")
    align_boundary: bool = option(False, unit="1",
                                  doc="pull the faces along the boundary to the cross containing the boundary "
                                      "direction")
    boundary_weight: float = option(100.0, min=0.0, unit="1",
                                    doc="weight of the boundary alignment term (replaces smoothing * c_f on boundary "
                                        "faces)")


def cross_field(V, F, dir1, sigma1=None, sigma2=None, boundary_vertex=None,
                opts: CrossFieldOptions = CrossFieldOptions()) -> dict:
    """CrossField record from per-vertex principal directions on the lifted surface V = (x, y, s).

    dir1: (nv,3) unit tangents (any arm of the cross; dir2 = N x dir1 is implied).
    sigma1, sigma2: principal stresses (N/m) used for the anisotropy weight (optional).
    opts: smoothing, boundary alignment (:class:`CrossFieldOptions`)."""
    smoothing, align_boundary, boundary_weight = opts.smoothing, opts.align_boundary, opts.boundary_weight
    V = np.ascontiguousarray(V, float)
    F = np.ascontiguousarray(F, np.int64)
    if len(dir1) != len(V):
        raise ValueError(f"dir1 has {len(dir1)} rows for {len(V)} vertices")
    fw = None
    if sigma1 is not None and sigma2 is not None:
        an = np.abs(np.asarray(sigma1) - np.asarray(sigma2))[F].mean(axis=1)
        med = np.median(an)
        fw = np.clip(an / med, 0.0, 1.0) if med > 0 else None
    if boundary_vertex is None:
        bnd = np.zeros(len(V), bool)
        bnd[np.unique(igl.boundary_facets(F)[0] if isinstance(igl.boundary_facets(F), tuple)
                      else igl.boundary_facets(F))] = True
    else:
        bnd = np.asarray(boundary_vertex, bool)
    theta, B1, B2, N, info = smooth_cross_field(V, F, dir1, smoothing, fw, align_boundary, boundary_weight)
    d1 = np.cos(theta)[:, None] * B1 + np.sin(theta)[:, None] * B2
    d2 = np.cross(N, d1)
    kv = signed_vertex_index(V, F, theta, info["edges"], bnd)
    sv = np.nonzero(kv)[0].astype(np.int64)
    return {
        "V": V, "F": F, "d1": d1, "d2": d2, "theta": theta,
        "singular_vertices": sv, "singular_index": kv[sv].astype(np.int64),
        "singular_positions": V[sv].copy(),
        "boundary_vertex": bnd.copy(),
        "smoothing": float(smoothing), "align_boundary": bool(align_boundary),
        "w_magnitude_min": info["w_magnitude_min"],
    }
