"""FEMCheck's frame solver: analytic beam cases, exact energy split, mechanisms, load cases, the node."""
from __future__ import annotations

import numpy as np
import pytest
from test_fem_structures import funicular_gridshell, tripod, vault

from nodegraph.errors import NodeError
from nodegraph.testing import run_node
from nodes.fem import (
    FEMCheck,
    MechanismError,
    assemble_frame,
    face_areas,
    frame_check,
    frame_sections,
    load_vector,
    member_axes,
    solve_frame,
    structure_load_cases,
    support_dofs,
)
from nodes.sections import chs_properties
from nodes.sizing import size_members

E, G = 210e9, 210e9 / 2.6
P114 = chs_properties(0.1143, 0.0063)


def sections(m, p=P114):
    return {"A": np.full(m, p["A"]), "Iy": np.full(m, p["I"]), "Iz": np.full(m, p["I"]), "J": np.full(m, p["I_t"]),
            "E": E, "G": G}


def chain(direction, L=3.0, n=4):
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    V = np.outer(np.linspace(0, L, n + 1), d)
    edges = np.c_[np.arange(n), np.arange(1, n + 1)]
    return V, edges, d


@pytest.mark.parametrize("direction", [(1, 0, 0), (0, 0, 1), (0, 0, -1), (1, 2, 0.5), (-0.3, 0.1, -2)])
def test_cantilever_analytic(direction):
    """Tip force along, across the member and a tip torque: PL/EA, PL^3/3EI, PL^2/2EI, TL/GJ (exact for EB)."""
    V, edges, d = chain(direction)
    n = len(V)
    sup = np.zeros((n, 6), bool)
    sup[0] = True
    perp = np.cross(d, [0.3, 1.0, 0.2])
    perp /= np.linalg.norm(perp)
    P = np.zeros((3, n, 6))
    P[0, -1, :3] = 1e3 * d
    P[1, -1, :3] = 1e3 * perp
    P[2, -1, 3:] = 1e3 * d
    r = solve_frame(V, edges, sections(len(edges)), sup, P)
    u = r["u"][:, -1]
    L, EA, EI, GJ = 3.0, E * P114["A"], E * P114["I"], G * P114["I_t"]
    assert np.isclose(u[0, :3] @ d, 1e3 * L / EA, rtol=1e-10)
    assert np.isclose(u[1, :3] @ perp, 1e3 * L**3 / (3 * EI), rtol=1e-10)
    assert np.isclose(np.linalg.norm(u[1, 3:]), 1e3 * L**2 / (2 * EI), rtol=1e-10)
    assert np.isclose(u[2, 3:] @ d, 1e3 * L / GJ, rtol=1e-10)
    # energy split: pure axial, pure bending, pure torsion
    e = r["energy"].sum(axis=1)
    assert e[0, 0] / e[0].sum() > 1 - 1e-12 and e[1, 1] / e[1].sum() > 1 - 1e-12 and e[2, 2] / e[2].sum() > 1 - 1e-12
    assert np.allclose(e.sum(axis=1), r["work"], rtol=1e-10)
    # reactions balance the loads
    assert np.allclose(r["reactions"][:, 0, :3], -P[:, -1, :3], atol=1e-8)


def test_local_axes_orthonormal_right_handed():
    rng = np.random.default_rng(0)
    V = rng.standard_normal((30, 3))
    V[1] = V[0] + [0, 0, 2.0]  # a vertical member
    edges = np.c_[np.arange(0, 30, 2), np.arange(1, 30, 2)]
    L, R = member_axes(V, edges)
    assert np.allclose(np.einsum("eij,ekj->eik", R, R), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, 0] * L[:, None], V[edges[:, 1]] - V[edges[:, 0]])
    assert np.all(R[:, 2, 2] >= -1e-12)  # e_z points up (or is horizontal for vertical members)
    assert np.allclose(R[0, 1], [0, -1, 0]) and np.allclose(R[0, 2], [1, 0, 0])


def test_simply_supported_uniform_load_exact():
    """Consistent member loads: midspan 5qL^4/384EI, M_max qL^2/8, strain energy q^2 L^5 / (240 EI), exactly."""
    Lt, q0 = 6.0, 2.5e3
    V = np.c_[np.linspace(0, Lt, 3), np.zeros(3), np.full(3, 1.0)]
    edges = np.array([[0, 1], [1, 2]])
    sup = np.zeros((3, 6), bool)
    sup[0, :3] = True
    sup[2, 1:3] = True
    sup[:, 3] = True
    q = np.zeros((2, 3))
    q[:, 2] = -q0
    r = solve_frame(V, edges, sections(2), sup, np.zeros((3, 6)), q)
    EI = E * P114["I"]
    assert np.isclose(r["u"][0, 1, 2], -5 * q0 * Lt**4 / (384 * EI), rtol=1e-12)
    assert np.allclose(r["moment_max"], q0 * Lt**2 / 8, rtol=1e-12)
    assert np.isclose(r["energy"][0, :, 1].sum(), q0**2 * Lt**5 / (240 * EI), rtol=1e-12)
    assert np.isclose(r["energy"].sum(), r["work"][0], rtol=1e-12)
    assert np.allclose(r["reactions"][0, [0, 2], 2], q0 * Lt / 2, rtol=1e-12)


def test_fixed_fixed_beam_end_moments_and_axial_load():
    """One element clamped at both ends: end moments qL^2/12 (fixed-end forces), midspan moment qL^2/24;
    an axial distributed load gives end forces qL/2 and energy q^2 L^3 / (24 EA)."""
    Lt, q0 = 4.0, 1e3
    V = np.array([[0, 0, 0], [0, Lt, 0.0]])
    sup = np.ones((2, 6), bool)
    sup[1] = False
    sup[1, 0] = True  # leave the far end free along the member only (axial), else clamped
    sup[1, 2:] = True
    q = np.array([[0, 0, -q0]])
    r = solve_frame(V, np.array([[0, 1]]), sections(1), sup, np.zeros((2, 6)), q)
    f = r["end_forces"][0, 0]
    assert np.isclose(np.hypot(f[4], f[5]), q0 * Lt**2 / 12, rtol=1e-12)
    assert np.isclose(r["moment_max"][0, 0], q0 * Lt**2 / 12, rtol=1e-12)
    sup2 = np.ones((2, 6), bool)
    qa = np.array([[0, q0, 0]])  # along the member
    r2 = solve_frame(V, np.array([[0, 1]]), sections(1), sup2, np.zeros((2, 6)), qa)
    assert np.isclose(r2["end_forces"][0, 0, 0], -q0 * Lt / 2, rtol=1e-12)
    assert np.isclose(r2["energy"][0, 0, 0], q0**2 * Lt**3 / (24 * E * P114["A"]), rtol=1e-12)
    assert np.isclose(r2["energy"].sum(), r2["work"][0], rtol=1e-12)


def test_tripod_rigid_joints_close_to_truss_forces():
    """Point load at the apex of a pinned tripod: rigid-joint axial forces equal the statically determinate
    truss forces up to the tiny bending of the rigid apex joint; almost all energy is axial."""
    s = tripod()
    sz = size_members(s)
    r = frame_check(s, sz, load_cases=[{"name": "apex", "self_weight": 0.0, "area_load": 0.0, "vertex_load": 1.0}])
    assert np.allclose(r["axial_force"], s["axial_force"], rtol=1e-3)
    assert r["axial_energy_fraction"] > 0.9999
    assert np.allclose(r["reactions"][:3, 2].sum(), 50e3, rtol=1e-10)


def test_gridshell_energy_split_and_equilibrium():
    """Funicular gridshell (membrane-like): the paper's check, > 90% of the elastic energy axial; energy
    blocks sum to the external work; reactions balance the total load; FEM axial forces near the
    pin-jointed ones."""
    s = funicular_gridshell()
    sz = size_members(s)
    r = frame_check(s, sz)
    res = r["solve"]
    assert r["axial_energy_fraction"] > 0.9
    assert np.isclose(res["energy"][0].sum(), res["work"][0], rtol=1e-10)
    # K u = F on the free DOFs (F: area loads + consistent self-weight loads)
    sec = frame_sections(sz, sz["length"])
    _, P, q = structure_load_cases(s, sec["mass_per_m"])
    K = assemble_frame(s["V"], s["edges"], sec)["K"]
    F = load_vector(s["V"], s["edges"], P, q)[0]
    free = ~support_dofs(s).ravel()
    resid = (K @ res["u"][0].ravel() - F)[free]
    assert np.linalg.norm(resid) < 1e-11 * np.linalg.norm(F[free])
    total_load = -s["area_load_n_per_m2"] * face_areas(s["V"], s["face_vertices"], s["face_offsets"]).sum() \
        - 9.81 * np.sum(sz["mass"])
    assert np.isclose(r["reactions"][:, 2].sum(), -total_load, rtol=1e-10)
    # without the member self-weight (not in the form-finding) the frame's axial forces are close to the
    # pin-jointed design forces (relative l2 deviation 0.10, largest near the corners where joints bend)
    r0 = frame_check(s, sz, load_cases=[{"self_weight": 0.0}])
    interior = ~(s["supported"][s["edges"][:, 0]] & s["supported"][s["edges"][:, 1]])
    dev = np.linalg.norm((r0["axial_force"] - s["axial_force"])[interior]) / np.linalg.norm(s["axial_force"][interior])
    assert dev < 0.15, dev


def test_load_cases_superpose_and_scale():
    s = vault()
    sz = size_members(s)
    cases = [{"name": "dead"}, {"name": "double", "self_weight": 2.0, "area_load": 2.0},
             {"name": "snow", "self_weight": 0.0, "area_load": 0.0, "extra_area_load_n_per_m2": 1000.0},
             {"name": "sum", "self_weight": 1.0, "area_load": 1.0, "extra_area_load_n_per_m2": 1000.0}]
    r = frame_check(s, sz, load_cases=cases)
    u = r["solve"]["u"]
    assert np.allclose(u[1], 2 * u[0], rtol=1e-10, atol=1e-15)
    assert np.allclose(u[3], u[0] + u[2], rtol=1e-9, atol=1e-14)
    assert r["case_names"] == ["dead", "double", "snow", "sum"]
    assert np.isclose(r["max_displacement"], max(r["case_max_displacement"]))
    assert np.allclose(r["utilization"], r["utilization_cases"].max(axis=0))


def test_panel_load_source_and_point_loads():
    """The test structures' vertex_load is the same face lumping: both panel-load sources agree; a point
    load case equals the superposition."""
    s = vault()
    sz = size_members(s)
    a = frame_check(s, sz)
    b = frame_check(s, sz, panel_load_source="vertex_load")
    assert np.allclose(a["displacement"], b["displacement"], rtol=1e-12, atol=1e-16)
    v = 30
    point = {"name": "p", "self_weight": 0, "area_load": 0, "point_loads": [[v, 0, 0, -1e4]]}
    c = frame_check(s, sz, load_cases=[point])
    p = np.zeros_like(s["vertex_load"])
    p[v, 2] = -1e4
    d = frame_check(dict(s, vertex_load=p), sz, load_cases=[{"self_weight": 0, "area_load": 0, "vertex_load": 1}])
    assert np.allclose(c["displacement"], d["displacement"], rtol=1e-12, atol=1e-16)
    assert c["displacement"][v, 2] < 0


@pytest.mark.parametrize("solver", ["cholmod", "splu"])
def test_mechanism_names_the_unrestrained_vertices(solver):
    """A member hanging between two extra pinned vertices can twist about its axis: singular stiffness;
    the error names exactly those two vertices. A single support makes the whole shell a mechanism."""
    pytest.importorskip("sksparse") if solver == "cholmod" else None
    s = funicular_gridshell(nx=4, ny=4, lx=8.0, ly=8.0, rise=1.5)
    nv = len(s["V"])
    s2 = dict(s)
    s2["V"] = np.vstack([s["V"], [[20, 0, 0], [22, 0, 1.0]]])
    s2["edges"] = np.vstack([s["edges"], [[nv, nv + 1]]])
    s2["supported"] = np.r_[s["supported"], True, True]
    s2["axial_force"] = np.r_[s["axial_force"], 0.0]
    sz = size_members(s2)
    with pytest.raises(MechanismError) as ei:
        frame_check(s2, sz, solver=solver)
    assert ei.value.vertices.tolist() == [nv, nv + 1]
    assert frame_check(s2, sz, solver=solver, support_condition="fixed")["max_displacement"] > 0
    s3 = dict(s)
    s3["supported"] = np.zeros(nv, bool)
    s3["supported"][0] = True
    with pytest.raises(MechanismError) as ei:
        frame_check(s3, size_members(s3), solver=solver)
    assert len(ei.value.vertices) > nv // 2


def test_solvers_agree():
    pytest.importorskip("sksparse")
    s = funicular_gridshell(nx=6, ny=6, lx=12.0, ly=12.0, rise=2.0)
    sz = size_members(s)
    a = frame_check(s, sz, solver="cholmod")
    b = frame_check(s, sz, solver="splu")
    assert np.abs(a["displacement"] - b["displacement"]).max() < 1e-10 * np.abs(a["displacement"]).max()


def test_femcheck_node():
    s = funicular_gridshell(nx=6, ny=6, lx=12.0, ly=12.0, rise=2.0)
    sz = size_members(s)
    out, metrics = run_node(FEMCheck, inputs={"structure": s, "sizing": sz}, params={"displacement_limit_ratio": 500})
    res = out["result"]
    m, nv = len(s["edges"]), len(s["V"])
    assert res["displacement"].shape == (nv, 3) and res["end_forces"].shape == (m, 12)
    assert res["utilization"].shape == (m,)
    assert np.isclose(res["displacement_limit"], 12.0 / 500)
    assert metrics["axial_energy_fraction"] > 0.9
    assert np.isclose(metrics["axial_energy_fraction"] + metrics["bending_energy_fraction"]
                      + metrics["torsion_energy_fraction"], 1.0)
    assert np.isclose(metrics["total_mass_kg"], sz["total_mass_kg"])
    bad = dict(s, supported=np.zeros(nv, bool))
    with pytest.raises(NodeError, match="mechanism"):
        run_node(FEMCheck, inputs={"structure": bad, "sizing": sz})
    with pytest.raises(NodeError):
        run_node(FEMCheck, inputs={"structure": s, "sizing": sz}, params={"load_cases": [{"wind": 1.0}]})
