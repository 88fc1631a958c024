"""Synthetic StressField records for tests and benchmarks of CrossField / QuadExtract.

A planar domain is triangulated (``nodes.boundary``), a height field ``s(x, y)`` gives the design
surface, and the direction field comes either from a symmetric 2x2 "Hessian" field H(x, y)
(the Airy potential's Hessian for a stress field, or the Hessian of s for the principal-curvature
field) or from a designed cross-field angle with prescribed singularities.

Principal directions on the surface (paper section 4.1): the eigenvectors of I^{-1} H with
I = [[1 + s_x^2, s_x s_y], [s_x s_y, 1 + s_y^2]] the first fundamental form of z = s(x, y); a
projected direction abar is lifted to the 3D tangent a = (abar, grad s . abar). The two lifted
vectors are orthogonal in 3D because abar_1^T I abar_2 = 0 (generalized symmetric eigenproblem).
"""
from __future__ import annotations

import numpy as np

from nodes.boundary import make_boundary, triangulate_domain

__all__ = [
    "L_SHAPE",
    "SQUARE",
    "designed_cross_angle",
    "hessian_preset",
    "make_case",
    "principal_directions",
    "stress_field_record",
]

L_SHAPE = [[-2.0, -2.0], [2.0, -2.0], [2.0, 0.0], [0.0, 0.0], [0.0, 2.0], [-2.0, 2.0]]
SQUARE = [[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]]


def principal_directions(H: np.ndarray, grad_s: np.ndarray):
    """Generalized eigenproblem H abar = lambda I abar per vertex (H: (n,2,2), grad_s: (n,2)).

    Returns (lam (n,2) ascending, dir_small (n,3), dir_large (n,3)): unit 3D tangents of the
    smaller / larger eigenvalue, lifted with a = (abar, grad_s . abar).
    """
    sx, sy = grad_s[:, 0], grad_s[:, 1]
    I = np.empty_like(H)
    I[:, 0, 0] = 1 + sx * sx
    I[:, 1, 1] = 1 + sy * sy
    I[:, 0, 1] = I[:, 1, 0] = sx * sy
    L = np.linalg.cholesky(I)
    Li = np.linalg.inv(L)
    M = Li @ H @ np.swapaxes(Li, 1, 2)
    M = 0.5 * (M + np.swapaxes(M, 1, 2))
    lam, Y = np.linalg.eigh(M)
    A = np.swapaxes(Li, 1, 2) @ Y  # columns: abar_i with abar^T I abar = 1
    out = []
    for i in range(2):
        a = A[:, :, i]
        a3 = np.c_[a, np.sum(grad_s * a, axis=1)]
        out.append(a3 / np.linalg.norm(a3, axis=1, keepdims=True))
    return lam, out[0], out[1]


def stress_field_record(mesh: dict, H: np.ndarray, s=None, grad_s=None, phi=None) -> dict:
    """A StressField record on ``mesh`` (TriMesh) with Hessian field H (n,2,2) in N/m.

    s, grad_s: (n,) and (n,2) heights and gradients of the design surface (default flat)."""
    V2 = mesh["V"][:, :2]
    n = len(V2)
    s = np.zeros(n) if s is None else np.asarray(s, float)
    grad_s = np.zeros((n, 2)) if grad_s is None else np.asarray(grad_s, float)
    lam, d_small, d_large = principal_directions(H, grad_s)
    sx, sy = grad_s[:, 0], grad_s[:, 1]
    sqrt_delta = np.sqrt(1 + sx * sx + sy * sy)
    return {
        "V": np.c_[V2, s],
        "F": mesh["F"].astype(np.int64),
        "phi": np.zeros(n) if phi is None else np.asarray(phi, float),
        "hessian_phi": H.astype(float),
        "sigma1": sqrt_delta * lam[:, 1],
        "sigma2": sqrt_delta * lam[:, 0],
        "dir1": d_large,
        "dir2": d_small,
        "boundary_vertex": mesh["boundary_vertex"].copy(),
        "vertex_support": mesh["vertex_support"].copy(),
        "target": 0.0,
        "member_mass_kg": 0.0,
    }


def hessian_preset(name: str, xy: np.ndarray) -> np.ndarray:
    """Hessian fields of cubic Airy potentials phi = c r^2 + a x^3 + b x y^2 with an isotropic point
    at the origin: deviator ((3a - b) x, 2 b y) has winding sign(b (3a - b)), so
    ``star`` (index -1/2, b(3a-b) < 0), ``lemon`` (+1/2) and ``regular`` (no isotropic point).
    ``star2`` is the guide's phi = x^2 - y^2 + 0.3 x y^2 shifted so its star sits at the origin.
    """
    x, y = xy[:, 0], xy[:, 1]
    H = np.empty((len(xy), 2, 2))
    if name == "star2":  # phi = X^2 - Y^2 + 0.3 X Y^2 with X = x + 20/3
        H[:, 0, 0] = 2.0
        H[:, 1, 1] = 2.0 + 0.6 * x
        H[:, 0, 1] = H[:, 1, 0] = 0.6 * y
        return H
    c, a, b = {"star": (1.0, 0.1, -0.3), "lemon": (1.0, 0.1, 0.1), "regular": (1.0, 0.0, 0.0)}[name]
    if name == "regular":  # phi = x^2 - y^2 / 2 + 0.05 x^2 y  (no isotropic point on |x|,|y| <= 2)
        H[:, 0, 0] = 2.0 + 0.1 * y
        H[:, 1, 1] = -1.0
        H[:, 0, 1] = H[:, 1, 0] = 0.1 * x
        return H
    H[:, 0, 0] = 2 * c + 6 * a * x
    H[:, 1, 1] = 2 * c + 2 * b * x
    H[:, 0, 1] = H[:, 1, 0] = 2 * b * y
    return H


def designed_cross_angle(xy: np.ndarray, centers, indices, theta0: float = 0.0) -> np.ndarray:
    """Angle of a cross field with singularities of index k_i/4 at ``centers``:
    theta(x) = theta0 + sum_i (k_i / 4) arg(x - c_i)."""
    th = np.full(len(xy), float(theta0))
    for c, k in zip(centers, indices):
        d = xy - np.asarray(c, float)
        th += 0.25 * k * np.arctan2(d[:, 1], d[:, 0])
    return th


def _height(name: str, xy: np.ndarray):
    x, y = xy[:, 0], xy[:, 1]
    if name == "flat":
        return np.zeros(len(xy)), np.zeros((len(xy), 2)), np.zeros((len(xy), 2, 2))
    if name == "dome":  # s = 0.6 - 0.08 x^2 - 0.04 y^2 + 0.01 x y^2 (umbilic-free on the domain)
        s = 0.6 - 0.08 * x**2 - 0.04 * y**2 + 0.01 * x * y**2
        g = np.c_[-0.16 * x + 0.01 * y**2, -0.08 * y + 0.02 * x * y]
        H = np.empty((len(xy), 2, 2))
        H[:, 0, 0] = -0.16
        H[:, 1, 1] = -0.08 + 0.02 * x
        H[:, 0, 1] = H[:, 1, 0] = 0.02 * y
        return s, g, H
    if name == "saddle":  # s = 0.1 (x^2 - y^2) / 2 + 0.03 x y
        s = 0.05 * (x**2 - y**2) + 0.03 * x * y
        g = np.c_[0.1 * x + 0.03 * y, -0.1 * y + 0.03 * x]
        H = np.empty((len(xy), 2, 2))
        H[:, 0, 0] = 0.1
        H[:, 1, 1] = -0.1
        H[:, 0, 1] = H[:, 1, 0] = 0.03
        return s, g, H
    raise ValueError(f"unknown height preset {name!r}")


def make_case(field: str = "star", height: str = "flat", polygon=None, target_vertices: int = 2000,
              support="fixed", rotate_deg: float = 0.0, noise_deg: float = 0.0, seed: int = 0,
              designed=None, center=(0.0, 0.0)):
    """Build ``(stress_field, boundary)`` records.

    field: a Hessian preset (``star``, ``star2``, ``lemon``, ``regular``), ``curvature`` (principal
    curvature directions of s, i.e. H = Hess s) or ``designed`` with ``designed=(centers, indices)``.
    height: ``flat``, ``dome`` or ``saddle``. rotate_deg rotates the projected field (a deliberately
    misaligned field); noise_deg adds uniform angle noise per vertex. center (m): the Hessian
    presets are evaluated at xy - center (moves their isotropic point).
    """
    polygon = SQUARE if polygon is None else polygon
    boundary = make_boundary(polygon, support=support)
    mesh = triangulate_domain(boundary, target_vertices=target_vertices)
    xy = mesh["V"][:, :2]
    s, gs, Hs = _height(height, xy)
    if field == "curvature":
        H = Hs
    elif field == "designed":
        centers, indices = designed
        th = designed_cross_angle(xy, centers, indices)
        c, sn = np.cos(th), np.sin(th)
        # symmetric tensor with eigenvectors along theta: H = R diag(2, -1) R^T (in the plane)
        H = np.empty((len(xy), 2, 2))
        H[:, 0, 0] = 2 * c * c - sn * sn
        H[:, 1, 1] = 2 * sn * sn - c * c
        H[:, 0, 1] = H[:, 1, 0] = 3 * c * sn
        # cross-field index k/4 cannot come from a line field: set the directions explicitly below
    else:
        H = hessian_preset(field, xy - np.asarray(center, float))
    rec = stress_field_record(mesh, H, s=s, grad_s=gs)
    if field == "designed" or rotate_deg or noise_deg:
        rng = np.random.default_rng(seed)
        if field == "designed":
            th = designed_cross_angle(xy, *designed)
        else:
            d = rec["dir1"][:, :2]
            th = np.arctan2(d[:, 1], d[:, 0])
        th = th + np.deg2rad(rotate_deg) + np.deg2rad(noise_deg) * rng.uniform(-1, 1, len(th))
        abar = np.c_[np.cos(th), np.sin(th)]
        # I-orthogonal complement: abar2 = J I abar normalized, lifted
        sx, sy = gs[:, 0], gs[:, 1]
        Ia = np.c_[(1 + sx * sx) * abar[:, 0] + sx * sy * abar[:, 1], sx * sy * abar[:, 0] + (1 + sy * sy) * abar[:, 1]]
        abar2 = np.c_[-Ia[:, 1], Ia[:, 0]]
        d1 = np.c_[abar, np.sum(gs * abar, axis=1)]
        d2 = np.c_[abar2, np.sum(gs * abar2, axis=1)]
        rec["dir1"] = d1 / np.linalg.norm(d1, axis=1, keepdims=True)
        rec["dir2"] = d2 / np.linalg.norm(d2, axis=1, keepdims=True)
    return rec, boundary, mesh
