"""FEMCheck's solver against PyNite (PyNiteFEA, MIT), an independent FEM program (test-only dependency).

Displacements, rotations and member end forces (in global axes, so that the two programs' different
local-axis conventions do not matter) must agree within 1e-6 relative on three frames: a skew space
frame with members in every orientation (vertical ones included) and distributed loads, a pinned
rectangular plate grid with fixed supports, and an optimized-like gridshell (quad grid on a funicular
dome, forces from our solver) with self-weight and area loads.
"""
from __future__ import annotations

import numpy as np
import pytest
from test_fem_structures import funicular_gridshell

from nodes.fem import (
    frame_check,
    frame_sections,
    solve_frame,
    structure_load_cases,
    support_dofs,
)
from nodes.sizing import size_members

Pynite = pytest.importorskip("Pynite")


def pynite_frame(V, edges, sections, supports, loads, member_loads=None):
    """Solve one load case with PyNite; returns (u (nv,6), end forces in global axes (m,12))."""
    from Pynite import FEModel3D

    V = np.asarray(V, float)
    m = len(edges)
    E = np.broadcast_to(np.asarray(sections["E"], float), (m,))
    G = np.broadcast_to(np.asarray(sections["G"], float), (m,))
    model = FEModel3D()
    for i, (x, y, z) in enumerate(V):
        model.add_node(f"N{i}", float(x), float(y), float(z))
    for e, (a, b) in enumerate(edges):
        model.add_material(f"S{e}", float(E[e]), float(G[e]), 0.3, 0.0)
        model.add_section(f"X{e}", float(sections["A"][e]), float(sections["Iy"][e]), float(sections["Iz"][e]),
                          float(sections["J"][e]))
        model.add_member(f"M{e}", f"N{a}", f"N{b}", f"S{e}", f"X{e}")
    for i in np.flatnonzero(np.asarray(supports).any(axis=1)):
        model.def_support(f"N{i}", *[bool(x) for x in supports[i]])
    names = ("FX", "FY", "FZ", "MX", "MY", "MZ")
    for i, j in zip(*np.nonzero(loads)):
        model.add_node_load(f"N{i}", names[j], float(loads[i, j]))
    if member_loads is not None:
        for e, j in zip(*np.nonzero(member_loads)):
            w = float(member_loads[e, j])
            model.add_member_dist_load(f"M{e}", names[j], w, w)
    model.analyze_linear(check_stability=False)
    u = np.array([[getattr(model.nodes[f"N{i}"], k)["Combo 1"] for k in ("DX", "DY", "DZ", "RX", "RY", "RZ")]
                  for i in range(len(V))])
    fg = np.array([model.members[f"M{e}"].T().T @ np.asarray(model.members[f"M{e}"].f("Combo 1")).ravel()
                   for e in range(m)])
    return u, fg


def rel_diff(a, b):
    """max |a - b| / max |b| per quantity (translations, rotations, forces, moments separately)."""
    return float(np.abs(a - b).max() / np.abs(b).max())


def compare(V, edges, sections, supports, loads, member_loads=None):
    ours = solve_frame(V, edges, sections, supports, loads, member_loads)
    u_p, f_p = pynite_frame(V, edges, sections, supports, loads, member_loads)
    u, f = ours["u"][0], ours["end_forces_global"][0]
    fi = np.r_[0:3, 6:9]
    mi = np.r_[3:6, 9:12]
    return {"u": rel_diff(u[:, :3], u_p[:, :3]), "rot": rel_diff(u[:, 3:], u_p[:, 3:]),
            "force": rel_diff(f[:, fi], f_p[:, fi]), "moment": rel_diff(f[:, mi], f_p[:, mi])}


def space_frame():
    """A two-storey skew space frame: vertical columns, horizontal and inclined beams, braces; mixed
    sections with I_y != I_z (checks the local-axis convention of both programs agrees)."""
    rng = np.random.default_rng(3)
    base = np.array([[0, 0], [4, 0], [4, 3], [0, 3.0]])
    V = np.vstack([np.c_[base, np.full(4, z)] for z in (0.0, 3.0, 6.5)])
    V[8:, 0] += 0.7  # top storey sheared: inclined columns
    cols = [[i + 4 * s, i + 4 * (s + 1)] for s in range(2) for i in range(4)]
    rings = [[4 * s + i, 4 * s + (i + 1) % 4] for s in (1, 2) for i in range(4)]
    braces = [[0, 5], [1, 6], [6, 11], [7, 8], [4, 6]]
    edges = np.array(cols + rings + braces)
    m = len(edges)
    A = rng.uniform(2e-3, 6e-3, m)
    sections = {"A": A, "Iy": rng.uniform(4e-6, 2e-5, m), "Iz": rng.uniform(4e-6, 2e-5, m),
                "J": rng.uniform(2e-6, 1e-5, m), "E": 210e9, "G": 81e9}
    supports = np.zeros((len(V), 6), bool)
    supports[:4, :] = True
    loads = np.zeros((len(V), 6))
    loads[8:, :3] = rng.uniform(-2e4, 2e4, (4, 3))
    loads[5, 3:] = [1e3, -2e3, 5e2]
    q = np.zeros((m, 3))
    q[:, 2] = -rng.uniform(100, 600, m)
    q[8:, 0] = 150.0
    return V, edges, sections, supports, loads, q


def test_rotation_about_z_is_invariant_with_unequal_second_moments():
    """Our local axes follow global Z: rotating the whole frame (I_y != I_z) about Z rotates the results.
    (Vertical members take global X as reference, which does not rotate: they get I_y = I_z here.)"""
    V, edges, sections, supports, loads, q = space_frame()
    d = V[edges[:, 1]] - V[edges[:, 0]]
    vertical = np.hypot(d[:, 0], d[:, 1]) < 1e-9
    assert vertical.sum() == 4
    sections["Iz"] = np.where(vertical, sections["Iy"], sections["Iz"])
    r0 = solve_frame(V, edges, sections, supports, loads, q)
    c, s = np.cos(0.7), np.sin(0.7)
    Q = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    loads_r = np.hstack([loads[:, :3] @ Q.T, loads[:, 3:] @ Q.T])
    r1 = solve_frame(V @ Q.T, edges, sections, supports, loads_r, q @ Q.T)
    u0 = r0["u"][0]
    u1 = np.hstack([r1["u"][0, :, :3] @ Q, r1["u"][0, :, 3:] @ Q])
    assert rel_diff(u1, u0) < 1e-10
    assert rel_diff(r1["end_forces"][0][~vertical], r0["end_forces"][0][~vertical]) < 1e-10  # local axes rotate
    fg1 = (r1["end_forces_global"][0].reshape(-1, 4, 3) @ Q).reshape(-1, 12)
    assert rel_diff(fg1, r0["end_forces_global"][0]) < 1e-10


def test_unequal_second_moments_match_pynite_in_xz_planes():
    """For members in planes y = const with x_j > x_i PyNite's local axes (y = global Y, z = x cross Y)
    coincide with ours, so I_y != I_z can be compared directly: two portal arches in the planes y = 0
    and y = 2, linked only through the supports, loaded out of plane (bending about both axes, torsion)."""
    xs = np.array([0.0, 1.0, 2.5, 4.0, 5.0])
    zs = np.array([0.0, 2.0, 2.8, 2.0, 0.0])
    V = np.vstack([np.c_[xs, np.full(5, y), zs] for y in (0.0, 2.0)])
    edges = np.array([[i, i + 1] for i in range(4)] + [[5 + i, 6 + i] for i in range(4)])
    m = len(edges)
    rng = np.random.default_rng(7)
    sections = {"A": rng.uniform(2e-3, 5e-3, m), "Iy": rng.uniform(3e-6, 9e-6, m), "Iz": rng.uniform(1e-5, 3e-5, m),
                    "J": rng.uniform(2e-6, 8e-6, m), "E": 210e9, "G": 81e9}
    supports = np.zeros((len(V), 6), bool)
    supports[[0, 4, 5, 9]] = True
    loads = np.zeros((len(V), 6))
    loads[[1, 2, 3, 6, 7, 8], :3] = rng.uniform(-1e4, 1e4, (6, 3))
    q = np.zeros((m, 3))
    q[:, 1] = 300.0
    q[:, 2] = -500.0
    d = compare(V, edges, sections, supports, loads, q)
    assert max(d.values()) < 1e-6, d


def test_space_frame_matches_pynite():
    V, edges, sections, supports, loads, q = space_frame()
    I = sections["Iy"]
    sections = dict(sections, Iz=I)  # axisymmetric members: invariant to the local-axis convention
    d = compare(V, edges, sections, supports, loads, q)
    assert max(d.values()) < 1e-6, d


def plate_grid(nx=6, ny=4):
    x, y = np.meshgrid(np.linspace(0, 6, nx + 1), np.linspace(0, 4, ny + 1), indexing="ij")
    V = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)]
    idx = np.arange(x.size).reshape(x.shape)
    edges = np.vstack([np.c_[idx[:-1].ravel(), idx[1:].ravel()], np.c_[idx[:, :-1].ravel(), idx[:, 1:].ravel()]])
    return V, edges, idx


def test_flat_grid_fixed_supports_matches_pynite():
    """A flat beam grid (bending dominated) on two fixed edges, nodal loads and self-weight."""
    V, edges, idx = plate_grid()
    m = len(edges)
    sections = {"A": np.full(m, 3e-3), "Iy": np.full(m, 1.2e-5), "Iz": np.full(m, 1.2e-5), "J": np.full(m, 2.4e-5),
                    "E": 210e9, "G": 81e9}
    supports = np.zeros((len(V), 6), bool)
    supports[idx[0]] = True
    supports[idx[-1]] = True
    loads = np.zeros((len(V), 6))
    loads[:, 2] = -5e3
    loads[idx[3, 2], 0] = 2e3
    q = np.zeros((m, 3))
    q[:, 2] = -250.0
    d = compare(V, edges, sections, supports, loads, q)
    assert max(d.values()) < 1e-6, d


def test_gridshell_matches_pynite():
    """A funicular gridshell (stand-in for an optimized one, tests/test_fem_structures.py), CHS sections
    sized from its forces, self-weight (consistent member loads) and area load, pinned supports."""
    structure = funicular_gridshell(nx=8, ny=6, lx=16.0, ly=12.0, rise=2.5)
    sizing = size_members(structure)
    V = structure["V"]
    edges = structure["edges"]
    L = np.linalg.norm(V[edges[:, 1]] - V[edges[:, 0]], axis=1)
    sec = frame_sections(sizing, L)
    _names, P, q = structure_load_cases(structure, sec["mass_per_m"])
    d = compare(V, edges, sec, support_dofs(structure), P[0], q[0])
    assert max(d.values()) < 1e-6, d
    r = frame_check(structure, sizing)
    assert r["axial_energy_fraction"] > 0.9


def test_optimized_gridshell_from_the_pipeline_matches_pynite(tmp_path):
    """The issue's 'optimized gridshell': the demo graph (form finding, quad extraction, planarization,
    iterative sizing) at a coarse resolution, analysed by our solver and by PyNite."""
    from pathlib import Path

    import nodegraph

    g = nodegraph.load_graph(Path(__file__).resolve().parents[1] / "graphs" / "demo.json")
    r = nodegraph.run(g, overrides={"boundary.target_vertices": 500, "edge_length": 2.5},
                      targets=["sizing.sizing"], cache_dir=tmp_path / "cache")
    structure = r.node_outputs["planar"]["structure"]
    sizing = r.node_outputs["sizing"]["sizing"]
    V, edges = structure["V"], structure["edges"]
    assert len(edges) > 100 and np.ptp(V[:, 2]) > 1.0  # a real curved gridshell
    L = np.linalg.norm(V[edges[:, 1]] - V[edges[:, 0]], axis=1)
    sec = frame_sections(sizing, L)
    _names, P, q = structure_load_cases(structure, sec["mass_per_m"])
    d = compare(V, edges, sec, support_dofs(structure), P[0], q[0])
    assert max(d.values()) < 1e-6, d
    assert frame_check(structure, sizing)["axial_energy_fraction"] > 0.9


def test_second_order_sway_frame_against_pynite_pdelta():
    """Second-order forces (nodes/stability.second_order, consistent geometric stiffness) of a two-bay
    two-storey sway frame with gravity and wind loads against PyNite's analyze_PDelta (the same
    Przemieniecki geometric stiffness, its own assembly and iteration): end forces and displacements
    within 1 % (relative to the largest value), and the second-order effect itself is large here."""
    from Pynite import FEModel3D

    from nodes.stability import frame_stability, second_order

    xs, zs, nsub = (0.0, 6.0, 12.0), (0.0, 4.0, 8.0), 3
    V, idx = [], {}
    for i, x in enumerate(xs):
        for j, z in enumerate(zs):
            idx[i, j] = len(V)
            V.append((x, 0.0, z))
    edges = []

    def chain(a, b):
        pa, pb = np.array(V[a]), np.array(V[b])
        prev = a
        for k in range(1, nsub):
            V.append(tuple(pa + (pb - pa) * k / nsub))
            edges.append((prev, len(V) - 1))
            prev = len(V) - 1
        edges.append((prev, b))

    for i in range(3):
        for j in range(2):
            chain(idx[i, j], idx[i, j + 1])          # columns
    for j in (1, 2):
        for i in range(2):
            chain(idx[i, j], idx[i + 1, j])          # beams
    V = np.array(V)
    edges = np.array(edges)
    m = len(edges)
    sec = {"A": np.full(m, 4.0e-3), "Iy": np.full(m, 2.0e-5), "Iz": np.full(m, 8.0e-5), "J": np.full(m, 1.0e-6),
           "E": 210e9, "G": 81e9}
    sup = np.zeros((len(V), 6), bool)
    for i in range(3):
        sup[idx[i, 0], :] = True                      # fixed bases
    sup[:, 1] = sup[:, 3] = sup[:, 5] = True          # in-plane frame (x-z)
    P = np.zeros((len(V), 6))
    for i in range(3):
        for j in (1, 2):
            P[idx[i, j], 2] = -4.0e5 if i == 1 else -2.5e5
    P[idx[0, 1], 0] = P[idx[0, 2], 0] = 1.0e4
    st = frame_stability(V, edges, sec, sup, P[None], np.zeros((1, m, 3)), uls=[True], n_sub=1)
    alpha = st["alpha_cr"][0, 0]
    assert 1.5 < alpha < 6.0                          # a frame where second-order effects matter
    lin = solve_frame(V, edges, sec, sup, P)
    so = second_order(V, edges, sec, sup, P, np.zeros((m, 3)), lin["axial_force"][0], tol=1e-10)
    assert so["converged"]

    model = FEModel3D()
    for i, (x, y, z) in enumerate(V):
        model.add_node(f"N{i}", float(x), float(y), float(z))
    model.add_material("S", 210e9, 81e9, 0.3, 0.0)
    model.add_section("X", 4.0e-3, 2.0e-5, 8.0e-5, 1.0e-6)
    for e, (a, b) in enumerate(edges):
        model.add_member(f"M{e}", f"N{a}", f"N{b}", "S", "X")
    for i in range(len(V)):
        if sup[i].any():
            model.def_support(f"N{i}", *[bool(x) for x in sup[i]])
    names = ("FX", "FY", "FZ", "MX", "MY", "MZ")
    for i, j in zip(*np.nonzero(P)):
        model.add_node_load(f"N{i}", names[j], float(P[i, j]))
    model.add_load_combo("C", {"Case 1": 1.0})
    model.analyze_PDelta(check_stability=False, max_iter=100)
    u_p = np.array([[getattr(model.nodes[f"N{i}"], k)["C"] for k in ("DX", "DY", "DZ", "RX", "RY", "RZ")]
                    for i in range(len(V))])
    f_p = np.array([model.members[f"M{e}"].T().T @ np.asarray(model.members[f"M{e}"].f("C")).ravel()
                    for e in range(m)])
    # ours in global axes
    from nodes.fem import _transform, member_axes
    _, R = member_axes(V, edges)
    f_o = np.einsum("eji,ej->ei", _transform(R), so["end_forces"])
    fi, mi = np.r_[0:3, 6:9], np.r_[3:6, 9:12]
    assert rel_diff(so["u"][:, :3], u_p[:, :3]) < 1e-2
    assert rel_diff(f_o[:, fi], f_p[:, fi]) < 1e-2
    assert rel_diff(f_o[:, mi], f_p[:, mi]) < 1e-2
    # and the second-order moments differ from the first-order ones by much more than the tolerance
    assert rel_diff(lin["end_forces_global"][0][:, mi], f_o[:, mi]) > 0.05
