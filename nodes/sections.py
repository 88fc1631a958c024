"""Steel hollow sections and grades: properties by formula, EN 1993-1-1 resistances (vectorized).

The section catalogue ``nodes/data/chs.csv`` lists circular hollow sections (CHS) as outer diameter
``D`` x wall thickness ``t`` (mm) from the standard dimension series of EN 10210-2 (hot finished) /
EN 10219-2 (cold formed). Every property is computed here by exact formulas for the idealized
annulus (no corner radii, no tolerances), so that nothing is copied from a published table:

* ``A = pi/4 (D^2 - d^2)``, ``d = D - 2t``               (area)
* ``I = pi/64 (D^4 - d^4)``                            (second moment, any diameter axis)
* ``W_el = 2 I / D``, ``W_pl = (D^3 - d^3) / 6``       (elastic, plastic section moduli)
* ``i = sqrt(I / A)``                                  (radius of gyration)
* ``I_t = 2 I``, ``W_t = 2 W_el``                      (St. Venant torsion constant and modulus)
* mass per metre ``= rho A``.

Check (tests): CHS 42.4x3.2 has A = 3.94 cm^2 and I = 7.62 cm^4, as in the published tables.

EN 1993-1-1 used here (``docs/structural.md`` has the derivation and the choices):

* cross-section class of a CHS in compression/bending (Table 5.2): ``d/t <= 50 eps^2`` class 1,
  ``<= 70 eps^2`` class 2, ``<= 90 eps^2`` class 3, else class 4, ``eps^2 = 235 MPa / f_y``;
* bending resistance: ``W_pl f_y`` (class 1, 2), ``W_el f_y`` (class 3); class 4 is not supported
  (such sections are excluded from sizing);
* flexural buckling (6.3.1.2): ``lambda_bar = L_cr / (i lambda_1)``, ``lambda_1 = pi sqrt(E / f_y)``,
  ``Phi = 0.5 (1 + alpha (lambda_bar - 0.2) + lambda_bar^2)``,
  ``chi = min(1, 1 / (Phi + sqrt(Phi^2 - lambda_bar^2)))``; buckling curve ``a`` (alpha 0.21) for hot
  finished, ``c`` (alpha 0.49) for cold formed hollow sections (Table 6.2).
"""
from __future__ import annotations

from importlib import resources

import numpy as np

__all__ = [
    "BUCKLING_ALPHA",
    "GRADES",
    "bending_modulus",
    "buckling_reduction",
    "cable_catalogue",
    "chs_properties",
    "grade_properties",
    "load_chs_catalogue",
    "member_utilization",
    "section_class",
    "section_names",
]

#: steel grades: nominal yield strength f_y (Pa) for t <= 40 mm (EN 1993-1-1 Table 3.1 / EN 10210-1)
GRADES = {"S235": 235e6, "S275": 275e6, "S355": 355e6, "S420": 420e6, "S460": 460e6}
STEEL_E = 210e9  #: Pa, EN 1993-1-1 3.2.6
STEEL_NU = 0.3
STEEL_DENSITY = 7850.0  #: kg/m^3, EN 1991-1-1 Table A.4

#: imperfection factor alpha per section kind (EN 1993-1-1 Table 6.1/6.2, hollow sections)
BUCKLING_ALPHA = {"hot_finished": 0.21, "cold_formed": 0.49}


def grade_properties(grade: str) -> dict:
    """``{"grade", "f_y", "E", "G", "nu", "density"}`` (Pa, Pa, Pa, 1, kg/m^3) of a steel grade."""
    if grade not in GRADES:
        raise ValueError(f"unknown steel grade {grade!r}; known: {sorted(GRADES)}")
    return {"grade": grade, "f_y": GRADES[grade], "E": STEEL_E, "G": STEEL_E / (2.0 * (1.0 + STEEL_NU)),
            "nu": STEEL_NU, "density": STEEL_DENSITY}


def chs_properties(D, t, density: float = STEEL_DENSITY) -> dict:
    """Properties of circular hollow sections, outer diameter ``D`` and wall ``t`` in metres (arrays).

    Returns a dict of arrays (SI): ``D, t, A (m^2), I (m^4), W_el, W_pl (m^3), i (m), I_t (m^4),
    W_t (m^3), mass_per_m (kg/m), d_over_t``.
    """
    D = np.asarray(D, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if np.any(t <= 0) or np.any(2 * t > D):
        raise ValueError("CHS needs 0 < t <= D/2")
    d = D - 2.0 * t
    A = np.pi / 4.0 * (D**2 - d**2)
    I = np.pi / 64.0 * (D**4 - d**4)
    W_el = 2.0 * I / D
    W_pl = (D**3 - d**3) / 6.0
    return {"D": D, "t": t, "A": A, "I": I, "W_el": W_el, "W_pl": W_pl, "i": np.sqrt(I / A), "I_t": 2.0 * I,
            "W_t": 2.0 * W_el, "mass_per_m": density * A, "d_over_t": D / t}


def section_names(D, t) -> np.ndarray:
    """``'CHS 114.3x6.3'`` names from D, t in metres."""
    D = np.atleast_1d(np.asarray(D, dtype=np.float64)) * 1e3
    t = np.atleast_1d(np.asarray(t, dtype=np.float64)) * 1e3
    return np.array([f"CHS {d:g}x{w:g}" for d, w in zip(np.round(D, 2), np.round(t, 2))], dtype=str)


def load_chs_catalogue(density: float = STEEL_DENSITY) -> dict:
    """The CHS catalogue ``nodes/data/chs.csv``, sorted by mass per metre (then by D), with properties.

    Returns the dict of :func:`chs_properties` plus ``name`` (unicode array).
    """
    text = resources.files("nodes").joinpath("data/chs.csv").read_text()
    rows = [ln.split(",") for ln in text.splitlines() if ln and not ln.startswith("#") and not ln.startswith("D_")]
    Dt = np.array(rows, dtype=np.float64) * 1e-3
    props = chs_properties(Dt[:, 0], Dt[:, 1], density)
    order = np.lexsort((props["D"], props["mass_per_m"]))
    cat = {k: v[order] for k, v in props.items()}
    cat["name"] = section_names(cat["D"], cat["t"])
    return cat


def section_class(d_over_t, f_y) -> np.ndarray:
    """Cross-section class 1..4 of a CHS (EN 1993-1-1 Table 5.2, sheet 3)."""
    eps2 = 235e6 / np.asarray(f_y, dtype=np.float64)
    r = np.asarray(d_over_t, dtype=np.float64)
    return np.where(r <= 50 * eps2, 1, np.where(r <= 70 * eps2, 2, np.where(r <= 90 * eps2, 3, 4))).astype(np.int64)


def bending_modulus(W_pl, W_el, cls) -> np.ndarray:
    """Section modulus for the bending resistance: W_pl for class 1/2, W_el for class 3 (nan for class 4)."""
    cls = np.asarray(cls)
    return np.where(cls <= 2, W_pl, np.where(cls == 3, W_el, np.nan))


def buckling_reduction(L_cr, i, E, f_y, alpha) -> tuple[np.ndarray, np.ndarray]:
    """Flexural buckling: ``(chi, lambda_bar)`` of EN 1993-1-1 6.3.1.2 (arrays broadcast)."""
    lam1 = np.pi * np.sqrt(np.asarray(E, dtype=np.float64) / np.asarray(f_y, dtype=np.float64))
    lam = np.asarray(L_cr, dtype=np.float64) / (np.asarray(i, dtype=np.float64) * lam1)
    phi = 0.5 * (1.0 + alpha * (lam - 0.2) + lam**2)
    chi = 1.0 / (phi + np.sqrt(np.maximum(phi**2 - lam**2, 0.0)))
    return np.minimum(chi, 1.0), lam


def member_utilization(N, M, A, W, i, L_cr, cls, *, E, f_y, alpha, gamma_m0=1.0, gamma_m1=1.0, c_m=1.0):
    """Utilization of CHS members under axial force ``N`` (N, tension positive) and bending moment ``M``
    (N*m, the largest resultant sqrt(M_y^2 + M_z^2) along the member). All arrays broadcast.

    ``U = max(U_section, U_member)`` with

    * cross-section (6.2.1(7), linear and conservative): ``U_section = |N| / (A f_y/gamma_M0) + M / (W f_y/gamma_M0)``;
    * member in compression (6.3.3 with Annex B interaction factor, no lateral-torsional buckling for a CHS):
      ``U_member = |N| / (chi A f_y/gamma_M1) + k M / (W f_y/gamma_M1)`` with ``n = |N| / (chi A f_y/gamma_M1)``
      and ``k = C_m (1 + min(lambda_bar - 0.2, 0.8) n)`` (class 1/2) or ``C_m (1 + 0.6 min(lambda_bar, 1) n)``
      (class 3); ``C_m`` defaults to 1 (conservative; Annex B gives 0.4..1 from the moment diagram).

    Class 4 sections give ``inf``.
    """
    N = np.asarray(N, dtype=np.float64)
    M = np.abs(np.asarray(M, dtype=np.float64))
    N_pl = A * f_y
    M_rk = W * f_y
    u_sec = np.abs(N) / (N_pl / gamma_m0) + M / (M_rk / gamma_m0)
    chi, lam = buckling_reduction(L_cr, i, E, f_y, alpha)
    n = np.abs(N) / (chi * N_pl / gamma_m1)
    lam_term = np.where(np.asarray(cls) <= 2, np.clip(lam - 0.2, 0.0, 0.8), 0.6 * np.minimum(lam, 1.0))
    k = c_m * (1.0 + lam_term * n)
    u_mem = np.where(N < 0, n + k * M / (M_rk / gamma_m1), 0.0)
    u = np.maximum(u_sec, u_mem)
    return np.where(np.asarray(cls) >= 4, np.inf, u)


#: nominal diameters (mm) of the spiral-strand cable catalogue used for bracing
CABLE_DIAMETERS_MM = (6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 32, 36, 40)


def cable_catalogue(*, fill_factor: float = 0.77, f_u: float = 1570e6, spinning_loss: float = 0.9,
                    gamma_r: float = 0.9, E: float = 160e9, density: float = STEEL_DENSITY) -> dict:
    """Spiral-strand cables by formula (no table copied), sorted by diameter:

    * metallic area ``A = fill_factor pi d^2 / 4`` (fill factor of a spiral strand, about 0.75-0.77);
    * characteristic breaking force ``F_uk = spinning_loss A f_u`` (wire tensile strength f_u = 1570 MPa);
    * design resistance ``F_Rd = F_uk / (1.5 gamma_R)`` (the form of EN 1993-1-11 6.2, gamma_R = 0.9 here;
      check the National Annex);
    * modulus ``E`` = 160 GPa (a typical spiral-strand value), mass per metre ``density A``.

    The defaults are engineering assumptions stated here, not a manufacturer's data sheet. Returns
    ``{"name", "d", "A", "F_uk", "F_Rd", "E", "mass_per_m"}`` (SI)."""
    d = np.asarray(CABLE_DIAMETERS_MM, dtype=np.float64) * 1e-3
    A = fill_factor * np.pi * d**2 / 4.0
    F_uk = spinning_loss * A * f_u
    return {"name": np.array([f"cable {x:g}" for x in CABLE_DIAMETERS_MM]), "d": d, "A": A, "F_uk": F_uk,
            "F_Rd": F_uk / (1.5 * gamma_r), "E": float(E), "mass_per_m": density * A}
