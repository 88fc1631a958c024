"""Synthetic quad meshes for tests and benchmarks of Planarize (no QuadExtract needed).

A regular quad grid over the rectangle [0, a] x [0, b] lifted onto a translational surface (so that
its quads are planar): a barrel vault z = h (1 - 4u^2) spanning in x, or an elliptic paraboloid
z = h (1 - 2(u^2 + v^2)), u = x/a - 1/2, v = y/b - 1/2; then perturbed by a smooth bump of
amplitude ``bump`` (m, interior only: sin(pi x/a) sin(2 pi y/b) in z and sin(pi y/b) sin(pi x/a) in x)
and optional white noise. The perturbed mesh is neither planar nor in equilibrium.
"""
from __future__ import annotations

import numpy as np

from nodes.boundary import make_boundary

__all__ = ["barrel_case", "dome_case", "grid_mesh", "polymesh"]


def grid_mesh(nx=6, ny=6, a=10.0, b=10.0, h=2.0, bump=0.0, noise=0.0, kind="barrel", seed=0):
    """Returns (V, face_vertices, face_offsets, boundary_vertex, boundary_loop) (loop counter-clockwise)."""
    xs, ys = np.linspace(0, a, nx + 1), np.linspace(0, b, ny + 1)
    X, Y = np.meshgrid(xs, ys, indexing="xy")
    V = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    u, v = V[:, 0] / a - 0.5, V[:, 1] / b - 0.5
    V[:, 2] = h * (1 - 4 * u**2) if kind == "barrel" else h * (1 - 2 * (u**2 + v**2))

    def idx(i, j):
        return j * (nx + 1) + i

    I, J = (g.ravel() for g in np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy"))
    F = np.c_[idx(I, J), idx(I + 1, J), idx(I + 1, J + 1), idx(I, J + 1)]
    bnd = np.isclose(V[:, 0], 0) | np.isclose(V[:, 0], a) | np.isclose(V[:, 1], 0) | np.isclose(V[:, 1], b)
    V[:, 2] += bump * np.sin(np.pi * V[:, 0] / a) * np.sin(2 * np.pi * V[:, 1] / b) * (~bnd)
    V[~bnd, 0] += bump * np.sin(np.pi * V[~bnd, 1] / b) * np.sin(np.pi * V[~bnd, 0] / a)
    if noise:
        V[~bnd] += noise * np.random.default_rng(seed).normal(size=(int((~bnd).sum()), 3))
    loop = np.r_[[idx(i, 0) for i in range(nx)], [idx(nx, j) for j in range(ny)],
                 [idx(i, ny) for i in range(nx, 0, -1)], [idx(0, j) for j in range(ny, 0, -1)]].astype(np.int64)
    return V, F.ravel().astype(np.int64), np.arange(0, 4 * len(F) + 1, 4, dtype=np.int64), bnd, loop


def barrel_case(nx=6, bump=0.05, a=10.0, **kw):
    """Barrel vault on a square, supported ('fixed', z = 0) on x = 0 and x = a, free edges y = 0, a.
    Returns (V, fv, fo, boundary_vertex, vertex_support, Boundary record)."""
    V, fv, fo, bnd, _loop = grid_mesh(nx, nx, a=a, b=a, bump=bump, kind="barrel", **kw)
    B = make_boundary([[0, 0], [a, 0], [a, a], [0, a]], z=0.0, support=["none", "fixed", "none", "fixed"])
    vs = np.full(len(V), -1, np.int8)
    vs[bnd] = 0
    vs[np.isclose(V[:, 0], 0) | np.isclose(V[:, 0], a)] = 2
    return V, fv, fo, bnd, vs, B


def dome_case(nx=6, bump=0.05, sign=1.0, a=10.0, **kw):
    """Paraboloid dome (sign=-1: a hanging net), fixed on its whole boundary; the Boundary polygon is the
    mesh's boundary loop with its heights (the boundary of a paraboloid is not level)."""
    V, fv, fo, bnd, loop = grid_mesh(nx, nx, a=a, b=a, bump=bump, kind="dome", **kw)
    V[:, 2] *= sign
    B = make_boundary(V[loop, :2], z=V[loop, 2], support="fixed")
    vs = np.full(len(V), -1, np.int8)
    vs[bnd] = 2
    return V, fv, fo, bnd, vs, B


def polymesh(V, fv, fo, bnd, vs) -> dict:
    """A PolyMesh record of the arrays (planarity left at 0)."""
    return {"V": V, "face_vertices": fv, "face_offsets": fo, "boundary_vertex": bnd, "vertex_support": vs,
            "planarity": np.zeros(len(fo) - 1)}
