"""CHS properties by formula, against numerical integration over the annulus and published values;
EN 1993-1-1 buckling reduction and section classes."""
from __future__ import annotations

import numpy as np
import pytest

from nodes.sections import (
    BUCKLING_ALPHA,
    buckling_reduction,
    chs_properties,
    grade_properties,
    load_chs_catalogue,
    member_utilization,
    section_class,
)


def test_chs_42_4x3_2_published_values():
    p = chs_properties(0.0424, 0.0032)
    assert round(p["A"] * 1e4, 2) == 3.94      # cm^2
    assert round(p["I"] * 1e8, 2) == 7.62      # cm^4
    assert np.isclose(p["mass_per_m"], 7850 * p["A"])


@pytest.mark.parametrize("D,t", [(0.0424, 0.0032), (0.1143, 0.0063), (0.508, 0.025)])
def test_chs_formulas_by_integration(D, t):
    """A, I, W_pl and W_el from a midpoint quadrature over the annulus in polar coordinates."""
    nr, nt = 400, 720
    r = D / 2 - t + (np.arange(nr) + 0.5) * t / nr
    th = (np.arange(nt) + 0.5) * 2 * np.pi / nt
    R, TH = np.meshgrid(r, th, indexing="ij")
    dA = R * (t / nr) * (2 * np.pi / nt)
    y = R * np.sin(TH)
    p = chs_properties(D, t)
    assert np.isclose(dA.sum(), p["A"], rtol=1e-9)
    assert np.isclose((y**2 * dA).sum(), p["I"], rtol=1e-5)
    assert np.isclose((np.abs(y) * dA).sum(), p["W_pl"], rtol=1e-5)   # plastic modulus = first moment of |y|
    assert np.isclose(p["I"] / (D / 2), p["W_el"])
    assert np.isclose(((R**2) * dA).sum(), p["I_t"], rtol=1e-5)       # polar moment = St. Venant J for a tube


def test_catalogue():
    cat = load_chs_catalogue()
    assert len(cat["name"]) > 150
    assert np.all(np.diff(cat["mass_per_m"]) >= 0)
    assert len(set(cat["name"].tolist())) == len(cat["name"])
    assert {21.3, 42.4, 114.3, 508.0} <= set(np.round(cat["D"] * 1e3, 1).tolist())
    assert "CHS 114.3x6.3" in cat["name"]
    assert np.all(cat["t"] * 2 < cat["D"])


def test_buckling_curves_against_independent_euler_load():
    """chi from lambda_bar computed independently via N_cr = pi^2 E I / L^2; tabulated values of
    EN 1993-1-1 Fig. 6.4 at lambda_bar = 1: curve a 0.666, curve c 0.540; chi = 1 for lambda_bar <= 0.2."""
    g = grade_properties("S355")
    p = chs_properties(0.1143, 0.0063)
    for alpha, chi1 in ((BUCKLING_ALPHA["hot_finished"], 0.666), (BUCKLING_ALPHA["cold_formed"], 0.540)):
        # length giving lambda_bar = 1: A f_y = N_cr
        L = np.pi * np.sqrt(g["E"] * p["I"] / (p["A"] * g["f_y"]))
        chi, lam = buckling_reduction(L, p["i"], g["E"], g["f_y"], alpha)
        assert np.isclose(lam, 1.0)
        assert abs(chi - chi1) < 6e-4
        chi0, _ = buckling_reduction(0.1 * L, p["i"], g["E"], g["f_y"], alpha)
        assert chi0 == 1.0
        # chi solves the Ayrton-Perry equation (1 - chi)(1 - chi lam^2) = alpha (lam - 0.2) chi
        for s in (0.5, 1.3, 2.5):
            c, lm = buckling_reduction(s * L, p["i"], g["E"], g["f_y"], alpha)
            assert np.isclose((1 - c) * (1 - c * lm**2), alpha * (lm - 0.2) * c)


def test_section_class_limits_and_utilization():
    assert section_class(50.0, 235e6) == 1 and section_class(50.1, 235e6) == 2
    assert section_class(90.0, 235e6) == 3 and section_class(91.0, 235e6) == 4
    assert section_class(90 * 235 / 355 + 0.1, 355e6) == 4
    g = grade_properties("S235")
    p = chs_properties(0.1143, 0.0063)
    kw = {"E": g["E"], "f_y": g["f_y"], "alpha": 0.21, "gamma_m0": 1.0, "gamma_m1": 1.1}
    N_pl = p["A"] * g["f_y"]
    # pure tension: N / N_pl
    assert np.isclose(member_utilization(0.5 * N_pl, 0.0, p["A"], p["W_pl"], p["i"], 3.0, 1, **kw), 0.5)
    # pure bending: M / M_pl
    assert np.isclose(member_utilization(0.0, 0.25 * p["W_pl"] * g["f_y"], p["A"], p["W_pl"], p["i"], 3.0, 1, **kw),
                      0.25)
    # compression: N / (chi N_pl / gamma_M1)
    chi, lam = buckling_reduction(3.0, p["i"], g["E"], g["f_y"], 0.21)
    u = member_utilization(-0.3 * N_pl, 0.0, p["A"], p["W_pl"], p["i"], 3.0, 1, **kw)
    assert np.isclose(u, 0.3 * 1.1 / chi)
    # interaction: n + k M/M_Rd with k = 1 + min(lam - 0.2, 0.8) n
    M = 0.2 * p["W_pl"] * g["f_y"]
    u = member_utilization(-0.3 * N_pl, M, p["A"], p["W_pl"], p["i"], 3.0, 1, **kw)
    n = 0.3 * 1.1 / chi
    assert np.isclose(u, n + (1 + min(lam - 0.2, 0.8) * n) * 0.2 * 1.1)
    assert np.isinf(member_utilization(-1.0, 0.0, p["A"], p["W_el"], p["i"], 3.0, 4, **kw))
