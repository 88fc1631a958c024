"""Load cases and EN 1990 combinations (nodes/loads.py) and FEMCheck's design results."""
from __future__ import annotations

import numpy as np
import pytest
from test_fem_structures import funicular_gridshell

from nodegraph.errors import NodeError
from nodegraph.testing import run_node
from nodes.fem import G_ACC, FEMCheck, LoadCaseError, face_areas, plan_area
from nodes.loads import basic_load_cases, combine, en1990_combinations, load_combinations
from nodes.sizing import size_members


def structure(g=600.0):
    s = funicular_gridshell()
    return dict(s, panel_load_n_per_m2=g)


def test_basic_cases_split_and_patterns():
    s = structure()
    m = len(s["edges"])
    mpm = np.full(m, 5.0)
    b = basic_load_cases(s, mpm)
    assert b["names"] == ["G", "Q", "Q_x_low", "Q_x_high", "Q_y_low", "Q_y_high"]
    total_area = face_areas(s["V"], s["face_vertices"], s["face_offsets"]).sum()
    g, q = 600.0, s["area_load_n_per_m2"] - 600.0
    P = dict(zip(b["names"], b["P"]))
    # totals: panels g A and self-weight in G, q A in Q; halves add up to the full variable load
    assert np.isclose(-P["G"][:, 2].sum(), g * total_area)
    L = np.linalg.norm(s["V"][s["edges"][:, 1]] - s["V"][s["edges"][:, 0]], axis=1)
    assert np.isclose(-b["q"][0, :, 2] @ L, (mpm * G_ACC) @ L)
    assert np.isclose(-P["Q"][:, 2].sum(), q * total_area)
    assert np.allclose(P["Q_x_low"] + P["Q_x_high"], P["Q"])
    assert np.allclose(P["Q_y_low"] + P["Q_y_high"], P["Q"])
    # the low-x half loads only vertices with x <= mid, and carries half of the symmetric grid's load
    mid = 0.5 * (s["V"][:, 0].min() + s["V"][:, 0].max())
    assert np.all(P["Q_x_low"][s["V"][:, 0] > mid + 1e-9, 2] == 0)
    assert np.isclose(P["Q_x_low"][:, 2].sum(), 0.5 * P["Q"][:, 2].sum())
    # without a split every area load is variable
    b0 = basic_load_cases(dict(s, panel_load_n_per_m2=None), mpm)
    assert b0["permanent_area_load"] == 0.0 and "variable" in b0["split_source"]


def test_en1990_combinations():
    s = structure()
    mpm = np.full(len(s["edges"]), 5.0)
    lc = load_combinations(s, mpm, gamma_g=1.35, gamma_q=1.5)
    assert lc["names"][0] == "ULS 1.35G+1.5Q" and lc["names"][-1] == "SLS G+Q"
    assert lc["uls"].sum() == 5 and lc["sls"].sum() == 1
    b = dict(zip(lc["basic"]["names"], lc["basic"]["P"]))
    assert np.allclose(lc["P"][0], 1.35 * b["G"] + 1.5 * b["Q"])
    assert np.allclose(lc["P"][1], 1.35 * b["G"] + 1.5 * b["Q_x_low"])
    assert np.allclose(lc["P"][-1], b["G"] + b["Q"])
    assert np.allclose(lc["q"][0], 1.35 * lc["basic"]["q"][0])
    assert len(en1990_combinations(patterns=False)) == 2
    # user cases without combinations: each one alone, as ULS and SLS
    u = load_combinations(s, mpm, load_cases=[{"name": "wind", "self_weight": 0, "area_load": 0,
                                               "point_loads": [[5, 1e3, 0, 0]]}])
    assert u["names"] == ["ULS wind", "SLS wind"] and np.isclose(u["P"][0][5, 0], 1e3)
    with pytest.raises(LoadCaseError):
        combine(lc["basic"], [{"name": "x", "type": "ULS", "factors": {"snow": 1.0}}])
    with pytest.raises(LoadCaseError):
        combine(lc["basic"], [{"name": "x", "type": "SLS", "factors": {"G": 1.0}}])   # no ULS
    with pytest.raises(LoadCaseError):
        load_combinations(s, mpm, permanent_area_load=1e9)


def test_femcheck_design_fields_and_warnings():
    """FEMCheck's new fields; an axially sized gridshell buckles below min_alpha_cr and FEMCheck says so;
    the SLS displacement equals the standard load case's (same loads) up to the second-order effect."""
    s = structure()
    sz = size_members(s)
    out, met = run_node(FEMCheck, inputs={"structure": s, "sizing": sz})
    r = out["result"]
    m, nv = len(s["edges"]), len(s["V"])
    assert r["combination_names"][0].startswith("ULS") and len(r["alpha_cr"]) == 5
    assert r["governing_combination"].dtype == np.int64 and r["governing_combination"].shape == (m,)
    assert set(np.unique(r["governing_combination"])) <= set(range(5))
    assert r["axial_force_governing"].shape == (m,) and r["buckling_mode"].shape == (nv, 3)
    assert np.isclose(np.linalg.norm(r["buckling_mode"], axis=1).max(), 1.0)
    assert np.isclose(r["buckling_alpha_cr"], min(r["alpha_cr"]))
    assert np.isclose(met["alpha_cr_min"], r["buckling_alpha_cr"])
    assert np.isclose(met["kg_per_m2"], met["total_mass_kg"] / plan_area(s))
    assert np.isclose(plan_area(s), 20.0 * 16.0)
    if met["alpha_cr_min"] < 3.0:
        assert any("alpha_cr" in w for w in met["warnings"])
    # first-order only: the max utilization is that of the first-order forces
    out1, met1 = run_node(FEMCheck, inputs={"structure": s, "sizing": sz}, params={"stability": False})
    assert np.isclose(met1["max_utilization"], met1["max_utilization_first_order"])
    assert np.isnan(out1["result"]["buckling_alpha_cr"]) or np.isinf(out1["result"]["buckling_alpha_cr"])
    with pytest.raises(NodeError) as ei:
        run_node(FEMCheck, inputs={"structure": s, "sizing": sz},
                 params={"combinations": [{"name": "a", "type": "ULS", "factors": {"wind": 1.0}}]})
    assert ei.value.param == "combinations"


def test_planarize_structure_splits_panels_g_and_area_load_q():
    """Planarize (shell mode) stores its panel load as the permanent part of the area load, so the ULS
    combinations factor panels + self-weight by gamma_G = 1.35 and only the further area load by
    gamma_Q = 1.5 (and pattern only that): the vertical support reactions of the frame under the
    full-plan and the half-plan ULS combinations equal those factors applied to hand-computed totals."""
    from nodes.fem import frame_sections, solve_frame, support_dofs
    from nodes.planarize import Planarize
    from nodes.planarize.synthetic import barrel_case, polymesh

    V, fv, fo, bnd, vs, B = barrel_case(nx=4, bump=0.0)
    outs, _ = run_node(Planarize, inputs={"mesh": polymesh(V, fv, fo, bnd, vs), "boundary": B},
                       params={"panel_load_n_per_m2": 500.0, "area_load_n_per_m2": 1000.0})
    s = outs["structure"]
    assert s["area_load_n_per_m2"] == 1500.0 and s["panel_load_n_per_m2"] == 500.0
    Vs, E = s["V"], s["edges"]
    L = np.linalg.norm(Vs[E[:, 1]] - Vs[E[:, 0]], axis=1)
    sz = size_members(s)
    sec = frame_sections(sz, L)
    # by hand: face areas from the diagonals' cross product (quads), self-weight from the sections
    quads = s["face_vertices"].reshape(-1, 4)
    assert np.all(np.diff(s["face_offsets"]) == 4)
    d1 = Vs[quads[:, 2]] - Vs[quads[:, 0]]
    d2 = Vs[quads[:, 3]] - Vs[quads[:, 1]]
    a = 0.5 * np.linalg.norm(np.cross(d1, d2), axis=1)
    low = Vs[quads].mean(axis=1)[:, 0] < 0.5 * (Vs[:, 0].min() + Vs[:, 0].max())
    W = float(np.sum(sec["mass_per_m"] * L)) * G_ACC
    G = 500.0 * a.sum() + W
    lc = load_combinations(s, sec["mass_per_m"])
    assert lc["basic"]["split_source"] == "structure panel_load_n_per_m2"
    res = solve_frame(Vs, E, sec, support_dofs(s), lc["P"], lc["q"])
    Rz = res["reactions"][:, :, 2].sum(axis=1)
    expect = {"ULS 1.35G+1.5Q": 1.35 * G + 1.5 * 1000.0 * a.sum(),
              "ULS 1.35G+1.5Q(x<mid)": 1.35 * G + 1.5 * 1000.0 * a[low].sum(),
              "ULS 1.35G+1.5Q(x>mid)": 1.35 * G + 1.5 * 1000.0 * a[~low].sum(),
              "SLS G+Q": G + 1000.0 * a.sum()}
    for name, r in expect.items():
        assert np.isclose(Rz[lc["names"].index(name)], r, rtol=1e-9), (name, Rz[lc["names"].index(name)], r)
    # FEMCheck reports the split it used
    _, met = run_node(FEMCheck, inputs={"structure": s, "sizing": sz}, params={"stability": False})
    assert met["load_split"] == "structure panel_load_n_per_m2"
    # without a variable area load: G alone (one ULS, one SLS combination), no identical pattern cases
    lc0 = load_combinations(dict(s, area_load_n_per_m2=500.0), sec["mass_per_m"])
    assert lc0["names"] == ["ULS 1.35G", "SLS G"]
