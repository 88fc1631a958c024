"""Synthetic Structure records for the FEM and sizing tests (imported by the other test files and
bench/fem.py), with checks that they are what they claim: pin-jointed equilibrium of the given axial
forces under the given vertex loads.

* :func:`funicular_gridshell`: a quad grid on a rectangle, all four edges supported; heights from the
  force density method (uniform force density, x, y kept on the grid: horizontal equilibrium holds
  by symmetry of the grid), loads = face area x area load shared by the face vertices, iterated until the
  form is funicular for its own area load. A stand-in for an optimized gridshell (membrane, pure axial).
* :func:`vault`: the same on a rectangle supported on two opposite edges (arches along y, x-members
  without force).
* :func:`tripod`: three pinned legs meeting at a loaded apex (statically determinate truss).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from nodes.fem import vertex_area_loads


def _grid(nx, ny, lx, ly):
    x, y = np.meshgrid(np.linspace(0, lx, nx + 1), np.linspace(0, ly, ny + 1), indexing="ij")
    idx = np.arange(x.size).reshape(x.shape)
    ex = np.c_[idx[:-1].ravel(), idx[1:].ravel()]      # along x
    ey = np.c_[idx[:, :-1].ravel(), idx[:, 1:].ravel()]  # along y
    quads = np.c_[idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()]
    V = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]
    return V, idx, ex, ey, quads


def _structure(V, edges, quads, supported, t, area_load):
    fz = vertex_area_loads(V, quads.ravel(), np.arange(0, quads.size + 1, 4), area_load)
    P = np.zeros_like(V)
    P[:, 2] = fz
    L = np.linalg.norm(V[edges[:, 1]] - V[edges[:, 0]], axis=1)
    N = t * L
    res = pin_jointed_residual(V, edges, N, P)
    res[supported] = 0.0
    return {
        "V": V, "edges": edges.astype(np.int64), "face_vertices": quads.ravel().astype(np.int64),
        "face_offsets": np.arange(0, quads.size + 1, 4, dtype=np.int64), "supported": supported,
        "vertex_support": np.where(supported, 2, -1).astype(np.int8), "axial_force": N, "force_density": t.copy(),
        "vertex_load": P, "residual": res, "planarity": np.zeros(len(quads)), "area_load_n_per_m2": float(area_load),
    }


def pin_jointed_residual(V, edges, N, P):
    """Norm of sum_j N_ij (V_j - V_i)/l_ij + P_i per vertex (N)."""
    d = V[edges[:, 1]] - V[edges[:, 0]]
    f = N[:, None] * d / np.linalg.norm(d, axis=1)[:, None]
    r = P.copy()
    np.add.at(r, edges[:, 0], f)
    np.add.at(r, edges[:, 1], -f)
    return np.linalg.norm(r, axis=1)


def _fdm_heights(V, edges, fixed, t, pz):
    """Solve sum_j t_ij (z_j - z_i) + pz_i = 0 at the free vertices (z = 0 at fixed ones)."""
    n = len(V)
    i, j = edges[:, 0], edges[:, 1]
    C = sp.coo_matrix((np.r_[t, t, -t, -t], (np.r_[i, j, i, j], np.r_[i, j, j, i])), shape=(n, n)).tocsr()
    free = np.flatnonzero(~fixed)
    z = np.zeros(n)
    # sum_j t (z_j - z_i) = -(C z)_i  ->  C z = pz
    z[free] = spla.spsolve(C[free][:, free].tocsc(), pz[free])
    return z


def funicular_gridshell(nx=10, ny=8, lx=20.0, ly=16.0, rise=3.0, area_load=1500.0, iterations=40):
    """A funicular quad gridshell on a lx x ly rectangle, supported on all four edges."""
    V, idx, ex, ey, quads = _grid(nx, ny, lx, ly)
    edges = np.vstack([ex, ey])
    supported = np.zeros(len(V), bool)
    supported[np.r_[idx[0], idx[-1], idx[:, 0], idx[:, -1]]] = True
    t = -np.ones(len(edges))
    for _ in range(iterations):
        pz = vertex_area_loads(V, quads.ravel(), np.arange(0, quads.size + 1, 4), area_load)
        z = _fdm_heights(V, edges, supported, -t, -pz)  # compression: force density -t > 0
        s = rise / z.max()   # scale heights: force densities scale by 1/s
        V[:, 2] = z * s
        t = t / s
    return _structure(V, edges, quads, supported, t, area_load)


def vault(nx=6, ny=10, lx=8.0, ly=16.0, rise=4.0, area_load=1500.0, iterations=40):
    """Barrel vault funicular for its area load, supported on the edges y = 0 and y = ly; the members along
    x carry no force in the design."""
    V, idx, ex, ey, quads = _grid(nx, ny, lx, ly)
    edges = np.vstack([ex, ey])
    supported = np.zeros(len(V), bool)
    supported[np.r_[idx[:, 0], idx[:, -1]]] = True
    t = np.r_[np.zeros(len(ex)), -np.ones(len(ey))]
    for _ in range(iterations):
        pz = vertex_area_loads(V, quads.ravel(), np.arange(0, quads.size + 1, 4), area_load)
        zc = _fdm_heights(V, ey, supported, -t[len(ex):], -pz)
        s = rise / zc.max()
        V[:, 2] = zc * s
        t = t / s
    return _structure(V, edges, quads, supported, t, area_load)


def tripod(h=4.0, r=3.0, P=-50e3):
    ang = np.deg2rad([90, 210, 330])
    V = np.vstack([np.c_[r * np.cos(ang), r * np.sin(ang), np.zeros(3)], [[0, 0, h]]])
    edges = np.array([[0, 3], [1, 3], [2, 3]])
    L = np.hypot(r, h)
    N = np.full(3, P / 3 * L / h)  # vertical equilibrium of the apex
    supported = np.array([True, True, True, False])
    Pv = np.zeros((4, 3))
    Pv[3, 2] = P
    return {"V": V, "edges": edges, "face_vertices": np.zeros(0, np.int64), "face_offsets": np.zeros(1, np.int64),
            "supported": supported, "vertex_support": np.array([2, 2, 2, -1], np.int8), "axial_force": N,
            "force_density": N / L, "vertex_load": Pv, "residual": np.zeros(4), "planarity": np.zeros(0),
            "area_load_n_per_m2": 0.0}


def test_gridshell_is_in_pin_jointed_equilibrium():
    s = funicular_gridshell()
    free = ~s["supported"]
    scale = np.abs(s["vertex_load"]).max()
    assert s["residual"][free].max() < 1e-8 * scale
    assert np.all(s["axial_force"] < 0)  # compression only
    assert abs(s["V"][:, 2].max() - 3.0) < 1e-12


def test_vault_and_tripod_equilibrium():
    for s in (vault(), tripod()):
        free = ~s["supported"]
        r = pin_jointed_residual(s["V"], s["edges"], s["axial_force"], s["vertex_load"])
        assert r[free].max() < 1e-8 * np.abs(s["vertex_load"]).max()
