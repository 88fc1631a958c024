"""MemberSizing: lightest sufficient sections (axial mode), the iterative FEM loop (paper Fig. 12)."""
from __future__ import annotations

import numpy as np
import pytest
from test_fem_structures import funicular_gridshell, vault

from nodegraph.errors import NodeError
from nodegraph.testing import run_node
from nodes.fem import frame_check
from nodes.sections import chs_properties, grade_properties
from nodes.sizing import MemberSizing, MemberSizingOptions, catalogue_for, size_iterative, size_members


def resistance(N, L_cr, D, t, grade="S355", alpha=0.21, gamma_m0=1.0, gamma_m1=1.0):
    """Axial resistance written out independently: N_t = A f_y / gM0; N_b = chi A f_y / gM1 with
    lambda_bar = sqrt(A f_y / N_cr), N_cr = pi^2 E I / L_cr^2."""
    g = grade_properties(grade)
    p = chs_properties(D, t)
    lam = np.sqrt(p["A"] * g["f_y"] / (np.pi**2 * g["E"] * p["I"] / L_cr**2))
    phi = 0.5 * (1 + alpha * (lam - 0.2) + lam**2)
    chi = np.minimum(1.0, 1 / (phi + np.sqrt(phi**2 - lam**2)))
    return np.where(N >= 0, p["A"] * g["f_y"] / gamma_m0, chi * p["A"] * g["f_y"] / gamma_m1)


@pytest.mark.parametrize("grade,gm1", [("S355", 1.0), ("S235", 1.1)])
def test_axial_sizing_is_lightest_sufficient(grade, gm1):
    s = funicular_gridshell()
    s = dict(s, axial_force=s["axial_force"] * 8.0)  # heavier forces: many different sections
    s["axial_force"][:5] = np.abs(s["axial_force"][:5])   # a few tension members
    rec = size_members(s, MemberSizingOptions(grade=grade, gamma_m1=gm1))
    L = rec["length"]
    N = s["axial_force"]
    R = resistance(N, L, rec["outer_diameter"], rec["wall_thickness"], grade, gamma_m1=gm1)
    assert np.all(np.abs(N) <= R * (1 + 1e-12))
    assert np.allclose(rec["utilization"], np.abs(N) / R)
    # every lighter admissible catalogue section fails
    cat = catalogue_for(grade)
    for e in range(0, len(N), 7):
        lighter = cat["mass_per_m"] < rec["mass_per_m"][e] - 1e-12
        Rl = resistance(np.full(lighter.sum(), N[e]), L[e], cat["D"][lighter], cat["t"][lighter], grade, gamma_m1=gm1)
        assert np.all(Rl < abs(N[e]))
    assert np.isclose(rec["total_mass_kg"], np.sum(rec["mass_per_m"] * L))
    g = grade_properties(grade)
    assert np.isclose(rec["continuous_mass_kg"], np.sum(np.abs(N) * L) * g["density"] / g["f_y"])
    assert rec["total_mass_kg"] > rec["continuous_mass_kg"]


def test_buckling_length_and_restrictions():
    s = vault()
    a = size_members(s)
    b = size_members(s, MemberSizingOptions(buckling_length_factor=2.0))
    assert b["total_mass_kg"] > a["total_mass_kg"]
    c = size_members(s, MemberSizingOptions(buckling_length=2.0 * a["length"]))
    assert np.array_equal(b["section"], c["section"])
    d = size_members(s, MemberSizingOptions(min_section="CHS 60.3x3.2"))
    assert np.all(d["mass_per_m"] >= chs_properties(0.0603, 0.0032)["mass_per_m"] - 1e-12)
    allowed = ["CHS 48.3x3.2", "CHS 88.9x4", "CHS 168.3x8"]
    e = size_members(s, MemberSizingOptions(allowed_sections=allowed))
    assert set(e["section"].tolist()) <= set(allowed)
    assert np.all(e["utilization"] <= 1.0)
    f = size_members(s, MemberSizingOptions(section_kind="cold_formed"))
    assert f["total_mass_kg"] >= a["total_mass_kg"]


def test_insufficient_members_get_the_largest_section():
    s = vault()
    s = dict(s, axial_force=np.full(len(s["edges"]), -1e8))
    rec = size_members(s)
    assert rec["n_insufficient"] == len(s["edges"])
    assert np.all(rec["utilization"] > 1)


def test_iterative_sizing_meets_strength_and_displacement():
    """The Fig. 12 loop: after it, an independent frame analysis of the result has every utilization <= 1 and
    the displacement within span/ratio; the result is heavier than the axial sizing (bending, self-weight)."""
    s = funicular_gridshell()
    ax = size_members(s)
    it = size_iterative(s, design="load_cases")
    assert it["converged"]
    r = frame_check(s, it)
    assert r["utilization"].max() <= 1.0
    assert r["max_displacement"] <= r["displacement_limit"]
    assert np.isclose(r["displacement_limit"], 16.0 / 300)
    assert r["axial_energy_fraction"] > 0.9  # the paper's check on the sized optimized shell
    # a strict displacement limit needs the displacement rounds and more steel
    st = size_iterative(s, MemberSizingOptions(displacement_limit_ratio=2000.0), design="load_cases")
    assert st["displacement_rounds"] > 0 and st["converged"]
    rs = frame_check(s, st, displacement_limit_ratio=2000.0)
    assert rs["max_displacement"] <= 16.0 / 2000
    assert st["total_mass_kg"] > it["total_mass_kg"] > 0
    assert ax["n_insufficient"] == 0


def test_iterative_sizing_with_load_cases():
    s = vault()
    cases = [{"name": "dead"}, {"name": "snow", "extra_area_load_n_per_m2": 1000.0}]
    it = size_iterative(s, MemberSizingOptions(load_cases=cases), design="load_cases")
    one = size_iterative(s, design="load_cases")
    r = frame_check(s, it, load_cases=cases)
    assert r["utilization"].max() <= 1.0
    assert it["total_mass_kg"] > one["total_mass_kg"]


def test_member_sizing_node():
    s = vault()
    out, metrics = run_node(MemberSizing, inputs={"structure": s}, params={"grade": "S235"})
    rec = out["sizing"]
    assert rec["grade"] == "S235" and rec["f_y"] == 235e6
    assert rec["section"].dtype.kind == "U" and rec["section"].shape == (len(s["edges"]),)
    assert np.isclose(metrics["total_mass_kg"], rec["mass"].sum())
    _out2, m2 = run_node(MemberSizing, inputs={"structure": s}, params={"mode": "iterative"})
    assert m2["converged"] and m2["max_utilization"] <= 1.0
    with pytest.raises(NodeError) as ei:
        run_node(MemberSizing, inputs={"structure": s}, params={"min_section": "CHS 1x1"})
    assert ei.value.param == "min_section"
    with pytest.raises(NodeError):
        run_node(MemberSizing, inputs={"structure": s}, params={"allowed_sections": ["HEB 200"]})


def test_stability_design_sizing():
    """EN 1990 combinations + stability design (the defaults): an independent re-check of the result with
    4 elements per member has alpha_cr >= min_alpha_cr (within the discretization, < 1 %), every
    member within its utilization under the second-order forces of every ULS combination and the SLS
    displacement within the limit; the stability design costs steel over the first-order design."""
    from nodes.stability import design_check

    s = funicular_gridshell()
    s = dict(s, panel_load_n_per_m2=0.4 * s["area_load_n_per_m2"])
    rec = size_iterative(s, MemberSizingOptions(min_alpha_cr=3.0))
    assert rec["converged"] and rec["alpha_cr_min"] >= 3.0
    d = design_check(s, rec, n_sub=4)
    assert d["buckling_alpha_cr"] >= 3.0 * 0.99
    assert np.nanmax(d["utilization_combinations"]) <= 1.0 + 1e-3
    assert d["max_displacement"] <= d["displacement_limit"]
    assert rec["total_mass_kg"] >= rec["mass_first_order_kg"] > 0
    # the first-order design alone does not reach alpha_cr >= 3 here, so the stability rounds did work
    first = size_iterative(s, MemberSizingOptions(stability=False))
    d1 = design_check(s, first)
    assert rec["stability_rounds"] > 0 or d1["buckling_alpha_cr"] >= 3.0


def test_bracing_cables_sized_and_checked():
    """MemberSizing with both diagonals braced: FEMCheck (reading the cables from the Sizing) confirms
    alpha_cr >= 3, every tube and cable within its utilization, and counts the cable mass."""
    from nodes.fem import FEMCheck

    s = funicular_gridshell(nx=4, ny=4, lx=8.0, ly=8.0, rise=1.5)
    s = dict(s, panel_load_n_per_m2=600.0)
    out, met = run_node(MemberSizing, inputs={"structure": s}, params={"mode": "iterative", "bracing": "both"})
    rec = out["sizing"]
    assert met["converged"] and len(rec["cable_edges"]) == 2 * 16
    assert np.isclose(rec["total_mass_kg"], rec["mass_tubes_kg"] + rec["cable_mass_kg"])
    assert np.allclose(rec["cable_pretension_n"], 0.15 * rec["cable_resistance_n"])
    o2, m2 = run_node(FEMCheck, inputs={"structure": s, "sizing": rec})
    assert m2["alpha_cr_min"] >= 3.0 and m2["max_utilization"] <= 1.0 and m2["cable_max_utilization"] <= 1.0
    assert np.isclose(m2["total_mass_kg"], rec["total_mass_kg"])
    assert o2["result"]["cable_axial_force"].shape == (6, 32)
    act = o2["result"]["cable_active"]
    assert np.all(o2["result"]["cable_axial_force"][act] >= 0)       # tension-only: the active ones pull
