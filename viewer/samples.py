"""Small synthetic records for tests and demos of the viewer, the USD export and the solids.

The records follow the field contracts of ``nodes/records.py`` (field names only; this module does
not import the node library). They are *not* results of the method: a quad grid is draped on a
dome ``z = h cos(pi x / 2a) cos(pi y / 2a)`` over the square ``[-a, a]^2`` and given smooth,
made-up fields with both signs (forces, stresses), so that every colour map has something to show.
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "CHS_TABLE",
    "dome_grid",
    "quad_planarity",
    "sample_boundary",
    "sample_cross_field",
    "sample_fem",
    "sample_poly_mesh",
    "sample_sizing",
    "sample_stress_field",
    "sample_structure",
]

#: a few circular hollow sections (EN 10219 sizes): name, outer diameter (m), wall thickness (m)
CHS_TABLE = (
    ("CHS 48.3x3.2", 0.0483, 0.0032),
    ("CHS 76.1x4.0", 0.0761, 0.0040),
    ("CHS 114.3x6.3", 0.1143, 0.0063),
    ("CHS 168.3x8.0", 0.1683, 0.0080),
)


def _height(x, y, a, h):
    return h * np.cos(0.5 * np.pi * x / a) * np.cos(0.5 * np.pi * y / a)


def dome_grid(n: int = 6, a: float = 5.0, h: float = 2.0):
    """Quad grid of ``n x n`` vertices on the dome. Returns ``(V, quads, edges, boundary)``:
    V (n*n,3) m, quads (q,4) counter-clockwise from +z, edges (m,2) unique, boundary (n*n,) bool."""
    t = np.linspace(-a, a, n)
    X, Y = np.meshgrid(t, t, indexing="xy")
    V = np.c_[X.ravel(), Y.ravel(), _height(X.ravel(), Y.ravel(), a, h)]
    idx = np.arange(n * n).reshape(n, n)  # idx[row=y, col=x]
    quads = np.c_[idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()]
    ex = np.c_[idx[:, :-1].ravel(), idx[:, 1:].ravel()]
    ey = np.c_[idx[:-1, :].ravel(), idx[1:, :].ravel()]
    edges = np.vstack([ex, ey]).astype(np.int64)
    boundary = np.zeros(n * n, bool)
    boundary[idx[0]] = boundary[idx[-1]] = boundary[idx[:, 0]] = boundary[idx[:, -1]] = True
    return V, quads.astype(np.int64), edges, boundary


def quad_planarity(V: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """Distance between the two diagonals of each quad divided by its mean edge length (records.py)."""
    p0, p1, p2, p3 = (V[quads[:, k]] for k in range(4))
    d1, d2 = p2 - p0, p3 - p1
    n = np.cross(d1, d2)
    nn = np.linalg.norm(n, axis=1)
    dist = np.abs(np.einsum("ij,ij->i", p1 - p0, n)) / np.where(nn > 0, nn, 1.0)
    mean_edge = 0.25 * sum(np.linalg.norm(b - a, axis=1) for a, b in ((p0, p1), (p1, p2), (p2, p3), (p3, p0)))
    return dist / mean_edge


def sample_structure(n: int = 6, a: float = 5.0, h: float = 2.0, force_scale: float = 50e3) -> dict:
    """A Structure record on the dome grid: compression in the middle, tension near the rim."""
    V, quads, edges, boundary = dome_grid(n, a, h)
    mid = 0.5 * (V[edges[:, 0]] + V[edges[:, 1]])
    rho2 = (mid[:, 0] ** 2 + mid[:, 1] ** 2) / a**2
    axial = force_scale * (rho2 - 0.45)  # both signs, N (tension positive)
    length = np.linalg.norm(V[edges[:, 1]] - V[edges[:, 0]], axis=1)
    nf = len(quads)
    return {
        "V": V,
        "edges": edges,
        "face_vertices": quads.ravel().astype(np.int64),
        "face_offsets": (4 * np.arange(nf + 1)).astype(np.int64),
        "supported": boundary.copy(),
        "vertex_support": np.where(boundary, 2, -1).astype(np.int8),
        "axial_force": axial,
        "force_density": axial / length,
        "vertex_load": np.c_[np.zeros((len(V), 2)), np.where(boundary, 0.0, -1e3)],
        "residual": np.zeros(len(V)),
        "planarity": quad_planarity(V, quads),
        "area_load_n_per_m2": 1000.0,
    }


def sample_sizing(structure: dict, f_y: float = 355e6, density: float = 7850.0) -> dict:
    """A Sizing record: the smallest CHS of CHS_TABLE whose area carries |N| at 0.8 f_y."""
    N = np.abs(structure["axial_force"])
    D = np.array([s[1] for s in CHS_TABLE])
    t = np.array([s[2] for s in CHS_TABLE])
    A = np.pi / 4 * (D**2 - (D - 2 * t) ** 2)
    I = np.pi / 64 * (D**4 - (D - 2 * t) ** 4)
    k = np.minimum(np.searchsorted(A * 0.8 * f_y, N), len(D) - 1)
    V, E = structure["V"], structure["edges"]
    L = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    mass = A[k] * L * density
    return {
        "section": np.array([CHS_TABLE[i][0] for i in k]),
        "outer_diameter": D[k],
        "wall_thickness": t[k],
        "area": A[k],
        "second_moment": I[k],
        "utilization": N / (A[k] * f_y),
        "mass": mass,
        "total_mass_kg": float(mass.sum()),
        "continuous_mass_kg": float((N * L).sum() * density / f_y),
        "grade": "S355",
        "E": 210e9,
        "G": 81e9,
        "density": density,
        "f_y": f_y,
    }


def sample_fem(structure: dict, max_displacement: float = 0.02, stability: bool = False) -> dict:
    """A FEMResult record: a downward bump vanishing at the supports (made up, not solved).

    ``stability``: also the fields of load combinations and buckling (made up): three combinations with
    their alpha_cr, a governing combination per member, the governing axial force (the Planarize force
    shifted, so that some members change sign) and a first buckling mode (antisymmetric, max norm 1)."""
    V = structure["V"]
    a = np.abs(V[:, :2]).max()
    bump = np.cos(0.5 * np.pi * V[:, 0] / a) * np.cos(0.5 * np.pi * V[:, 1] / a)
    u = np.zeros_like(V)
    u[:, 2] = -max_displacement * bump
    u[:, 0] = 0.2 * max_displacement * bump * np.sin(np.pi * V[:, 1] / a)
    m = len(structure["edges"])
    axial = structure["axial_force"] * 1.05
    end_forces = np.zeros((m, 12))
    end_forces[:, 0], end_forces[:, 6] = -axial, axial
    out = {
        "displacement": u,
        "rotation": np.zeros_like(V),
        "end_forces": end_forces,
        "axial_force": axial,
        "utilization": np.linspace(0.1, 0.9, m),
        "axial_energy_fraction": 0.97,
        "max_displacement": float(np.linalg.norm(u, axis=1).max()),
        "displacement_limit": 2 * a / 300,
    }
    if stability:
        E = np.asarray(structure["edges"])
        mid = 0.5 * (V[E[:, 0]] + V[E[:, 1]])
        shift = 0.25 * float(np.abs(axial).max())
        phi = np.zeros_like(V)
        phi[:, 2] = np.sin(np.pi * V[:, 0] / a) * bump  # antisymmetric in x, zero at the rim
        phi /= np.linalg.norm(phi, axis=1).max()
        out.update({
            "combination_names": ["ULS 1.35G+1.5Q", "ULS 1.35G+1.5Q x>0", "ULS 1.35G+1.5Q x<0"],
            "alpha_cr": [4.2, 5.1, 5.3],
            "governing_combination": np.where(mid[:, 0] > 0.1 * a, 1, np.where(mid[:, 0] < -0.1 * a, 2, 0)
                                              ).astype(np.int64),
            "axial_force_governing": axial - shift,
            "buckling_mode": phi,
            "buckling_alpha_cr": 4.2,
        })
    return out


def _grid_triangles(n: int) -> np.ndarray:
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return np.vstack([np.c_[a, b, c], np.c_[a, c, d]]).astype(np.int64)


def _surface_tangents(V, a, h):
    """Unit tangents of the dome along x and y at V (the lifted coordinate directions)."""
    k = 0.5 * np.pi / a
    sx = -h * k * np.sin(k * V[:, 0]) * np.cos(k * V[:, 1])
    sy = -h * k * np.cos(k * V[:, 0]) * np.sin(k * V[:, 1])
    tx = np.c_[np.ones(len(V)), np.zeros(len(V)), sx]
    ty = np.c_[np.zeros(len(V)), np.ones(len(V)), sy]
    return tx / np.linalg.norm(tx, axis=1)[:, None], ty / np.linalg.norm(ty, axis=1)[:, None]


def sample_stress_field(n: int = 12, a: float = 5.0, h: float = 2.0) -> dict:
    """A StressField record on a triangulated dome with made-up principal stresses of both signs."""
    t = np.linspace(-a, a, n)
    X, Y = np.meshgrid(t, t, indexing="xy")
    V = np.c_[X.ravel(), Y.ravel(), _height(X.ravel(), Y.ravel(), a, h)]
    F = _grid_triangles(n)
    r2 = (V[:, 0] ** 2 + V[:, 1] ** 2) / a**2
    sigma1 = 2e4 * (r2 - 0.2) + 5e3
    sigma2 = -3e4 * (1.0 - 0.5 * r2)
    tx, ty = _surface_tangents(V, a, h)
    boundary = (np.abs(V[:, 0]) >= a - 1e-12) | (np.abs(V[:, 1]) >= a - 1e-12)
    H = np.zeros((len(V), 2, 2))
    H[:, 0, 0], H[:, 1, 1] = sigma1, sigma2
    return {
        "V": V, "F": F, "phi": 0.5 * (sigma1 * V[:, 1] ** 2 + sigma2 * V[:, 0] ** 2),
        "hessian_phi": H, "sigma1": sigma1, "sigma2": sigma2, "dir1": tx, "dir2": ty,
        "boundary_vertex": boundary, "vertex_support": np.where(boundary, 2, -1).astype(np.int8),
        "target": float(np.abs(sigma1).mean() + np.abs(sigma2).mean()) * (2 * a) ** 2,
        "member_mass_kg": 0.0,
    }


def sample_cross_field(n: int = 12, a: float = 5.0, h: float = 2.0) -> dict:
    """A CrossField record: per-face direction rotating with the polar angle, plus two fake singularities."""
    sf = sample_stress_field(n, a, h)
    V, F = sf["V"], sf["F"]
    c = V[F].mean(axis=1)
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    nrm = np.cross(e1, e2)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    ang = 0.25 * np.arctan2(c[:, 1], c[:, 0])
    g = np.c_[np.cos(ang), np.sin(ang), np.zeros(len(F))]
    d1 = g - np.einsum("ij,ij->i", g, nrm)[:, None] * nrm
    d1 /= np.linalg.norm(d1, axis=1)[:, None]
    centre = int(np.argmin(np.linalg.norm(V[:, :2], axis=1)))
    other = int(np.argmin(np.linalg.norm(V[:, :2] - [0.5 * a, 0.5 * a], axis=1)))
    return {"V": V, "F": F, "d1": d1, "singular_vertices": np.array([centre, other], np.int64),
            "singular_index": np.array([1, -1], np.int64)}


def sample_poly_mesh(n: int = 8, a: float = 5.0, h: float = 2.0) -> dict:
    """A PolyMesh record: the dome quad grid with its planarity."""
    V, quads, _, boundary = dome_grid(n, a, h)
    return {"V": V, "face_vertices": quads.ravel(), "face_offsets": (4 * np.arange(len(quads) + 1)).astype(np.int64),
            "boundary_vertex": boundary, "vertex_support": np.where(boundary, 2, -1).astype(np.int8),
            "planarity": quad_planarity(V, quads)}


def sample_boundary(a: float = 5.0) -> dict:
    """A Boundary record: the square [-a, a]^2 at z = 0, all edges fixed."""
    poly = np.array([[-a, -a], [a, -a], [a, a], [-a, a]], float)
    return {"polygon": poly, "z": np.zeros(4), "support": np.full(4, 2, np.int8), "forces": np.zeros((4, 2)),
            "has_forces": False, "reoriented": False, "span": float(np.hypot(2 * a, 2 * a))}
