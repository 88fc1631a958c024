"""MemberSizing: steel sections per member from its forces (paper section 3.3 step 3, Fig. 12).

Two modes:

* ``"axial"``: for each member the lightest catalogue section (CHS, ``nodes/data/chs.csv``, sorted by
  mass per metre) that carries the member's axial force ``N`` of the Structure (tension positive):
  tension ``N <= A f_y / gamma_M0``; compression ``|N| <= chi A f_y / gamma_M1`` with flexural buckling to
  EN 1993-1-1 6.3.1 (buckling length = factor x member length unless given). Class 4 sections are
  excluded. This is "cross-sections chosen on basis of the forces we computed, such that the member has
  minimal weight" (section 3.3).
* ``"iterative"`` (Fig. 12: "selected according to maximum allowable stresses and maximum allowable
  displacement"), the loop of Karamba3D's cross-section optimizer: start from the axial sizing; run
  the rigid-jointed frame analysis (:func:`nodes.fem.frame_check`, self-weight of the current sections +
  area loads, every load case); give each member the lightest section whose EC3 utilization (axial +
  bending with buckling, :func:`nodes.sections.member_utilization`) under the member's current forces
  is <= ``max_utilization``; repeat until no section changes (after ``max_iterations // 2`` rounds
  sections may only grow, which guarantees termination). Then, while the maximum displacement exceeds
  ``span / displacement_limit_ratio``, lower the allowed utilization of all members by the factor
  ``limit / max_displacement`` (as Karamba scales the material strength) and resize (sections only grow);
  if the stiffened members then attract forces beyond ``max_utilization``, grow those (repair rounds).

The continuous estimate ``sum |N| l rho / f_y`` (the quantity the optimization minimized, paper Equ. (11):
volume = sum |f| l / sigma) is reported beside the catalogue mass.
"""
from __future__ import annotations

import numpy as np

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output, Param

from . import records  # noqa: F401  (registers the record port types)
from .fem import LOAD_CASES_DOC, LoadCaseError, MechanismError, frame_check, plan_area, stability_params
from .sections import (
    BUCKLING_ALPHA,
    GRADES,
    bending_modulus,
    grade_properties,
    cable_catalogue,
    load_chs_catalogue,
    member_utilization,
    section_class,
)

__all__ = [
    "MemberSizing",
    "catalogue_for",
    "choose_sections",
    "continuous_mass",
    "size_iterative",
    "size_members",
    "sizing_record",
    "utilization_table",
]


def catalogue_for(grade: str, min_section: str | None = None, allowed_sections=None) -> dict:
    """The CHS catalogue (sorted by mass per metre) restricted to class 1-3 for ``grade``, to the
    ``allowed_sections`` names (if given) and to sections at least as heavy as ``min_section``."""
    g = grade_properties(grade)
    cat = load_chs_catalogue(g["density"])
    cat["class"] = section_class(cat["d_over_t"], g["f_y"])
    cat["W"] = bending_modulus(cat["W_pl"], cat["W_el"], cat["class"])
    keep = cat["class"] <= 3
    names = cat["name"]
    if allowed_sections:
        allowed = [str(s) for s in allowed_sections]
        unknown = sorted(set(allowed) - set(names.tolist()))
        if unknown:
            raise ValueError(f"unknown sections {unknown[:5]}; names look like 'CHS 114.3x6.3'")
        keep &= np.isin(names, allowed)
    if min_section:
        hit = np.flatnonzero(names == min_section)
        if hit.size == 0:
            raise ValueError(f"unknown min_section {min_section!r}; names look like 'CHS 114.3x6.3'")
        keep &= cat["mass_per_m"] >= cat["mass_per_m"][hit[0]] - 1e-12
    if not keep.any():
        raise ValueError(f"no catalogue section is left for grade {grade} with these restrictions")
    return {k: v[keep] for k, v in cat.items()}


def utilization_table(N, M, L_cr, cat: dict, *, E, f_y, alpha, gamma_m0, gamma_m1, c_m=1.0) -> np.ndarray:
    """(m, ns) utilization of every catalogue section for every member's (N, M, L_cr); vectorized."""
    return member_utilization(np.asarray(N, dtype=np.float64)[:, None], np.asarray(M, dtype=np.float64)[:, None],
                              cat["A"][None], cat["W"][None], cat["i"][None],
                              np.asarray(L_cr, dtype=np.float64)[:, None], cat["class"][None], E=E, f_y=f_y,
                              alpha=alpha, gamma_m0=gamma_m0, gamma_m1=gamma_m1, c_m=c_m)


def choose_sections(U: np.ndarray, max_utilization: float = 1.0, at_least=None) -> tuple[np.ndarray, np.ndarray]:
    """Index of the first (lightest) sufficient section per member (``U <= max_utilization``), not below
    ``at_least`` (m,) if given; the heaviest allowed section where none suffices. Returns (index, ok)."""
    ok_table = U <= max_utilization
    if at_least is not None:
        ok_table &= np.arange(U.shape[1])[None, :] >= np.asarray(at_least)[:, None]
    ok = ok_table.any(axis=1)
    idx = np.where(ok, ok_table.argmax(axis=1), U.shape[1] - 1)
    if at_least is not None:
        idx = np.maximum(idx, at_least)
    return idx, ok


def continuous_mass(N, lengths, density, f_y) -> float:
    """sum |N| l rho / f_y (kg): the mass of fully stressed members (paper Equ. (11))."""
    return float(np.sum(np.abs(N) * lengths) * density / f_y)


def sizing_record(idx, cat: dict, lengths, utilization, g: dict, *, L_cr, alpha, gamma_m0, gamma_m1, c_m,
                  continuous_mass_kg: float, extra: dict | None = None) -> dict:
    """Assemble the Sizing record (contract in nodes/records.py) plus extra fields used by FEMCheck:
    ``buckling_length`` (m,) m, ``imperfection_alpha`` (m,), ``gamma_m0``, ``gamma_m1``, ``c_m``,
    ``section_class`` (m,), ``mass_per_m`` (m,) kg/m, ``length`` (m,) m."""
    mass = cat["mass_per_m"][idx] * lengths
    rec = {
        "section": cat["name"][idx].astype(str), "outer_diameter": cat["D"][idx].copy(),
        "wall_thickness": cat["t"][idx].copy(), "area": cat["A"][idx].copy(), "second_moment": cat["I"][idx].copy(),
        "utilization": np.asarray(utilization, dtype=np.float64), "mass": mass, "total_mass_kg": float(mass.sum()),
        "continuous_mass_kg": float(continuous_mass_kg), "grade": g["grade"], "E": g["E"], "G": g["G"],
        "density": g["density"], "f_y": g["f_y"],
        "buckling_length": np.asarray(L_cr, dtype=np.float64), "imperfection_alpha": np.full(len(idx), float(alpha)),
        "gamma_m0": float(gamma_m0), "gamma_m1": float(gamma_m1), "c_m": float(c_m),
        "section_class": cat["class"][idx].astype(np.int64), "mass_per_m": cat["mass_per_m"][idx].copy(),
        "length": np.asarray(lengths, dtype=np.float64),
    }
    if extra:
        rec.update(extra)
    return rec


def bracing_cables(structure: dict, diagonals: str) -> np.ndarray:
    """Diagonal cable members (k,2) across the quad faces of the Structure: ``"one"`` the diagonal
    (v0, v2) of each quad, ``"both"`` also (v1, v3); ``"none"`` no cables. Triangles and other polygons
    get none."""
    if diagonals == "none":
        return np.zeros((0, 2), dtype=np.int64)
    if diagonals not in ("one", "both"):
        raise ValueError(f"bracing must be 'none', 'one' or 'both', got {diagonals!r}")
    fv = np.asarray(structure["face_vertices"], dtype=np.int64)
    fo = np.asarray(structure["face_offsets"], dtype=np.int64)
    quads = np.flatnonzero(np.diff(fo) == 4)
    q = fv[fo[quads][:, None] + np.arange(4)[None, :]]
    c = [q[:, [0, 2]]] + ([q[:, [1, 3]]] if diagonals == "both" else [])
    return np.vstack(c).astype(np.int64)


def cable_fields(V, cable_edges, j, ccat: dict, pretension_ratio: float) -> dict:
    """The Sizing fields of the cables (chosen catalogue indices j): ``cable_edges``, ``cable_section``,
    ``cable_diameter`` m, ``cable_area`` m^2, ``cable_E`` Pa, ``cable_resistance_n`` (F_Rd), ``cable_pretension_n``
    (pretension_ratio F_Rd), ``cable_mass_per_m``, ``cable_length`` m, ``cable_mass_kg``."""
    Lc = np.linalg.norm(V[cable_edges[:, 1]] - V[cable_edges[:, 0]], axis=1) if len(cable_edges) else np.zeros(0)
    return {"cable_edges": cable_edges, "cable_section": ccat["name"][j].astype(str), "cable_diameter": ccat["d"][j],
            "cable_area": ccat["A"][j], "cable_E": ccat["E"], "cable_resistance_n": ccat["F_Rd"][j],
            "cable_pretension_n": pretension_ratio * ccat["F_Rd"][j], "cable_mass_per_m": ccat["mass_per_m"][j],
            "cable_length": Lc, "cable_mass_kg": float(np.sum(ccat["mass_per_m"][j] * Lc))}


def _lengths(structure):
    V = np.asarray(structure["V"], dtype=np.float64)
    e = np.asarray(structure["edges"], dtype=np.int64)
    return np.linalg.norm(V[e[:, 1]] - V[e[:, 0]], axis=1)


def _buckling_lengths(lengths, buckling_length_factor, buckling_length):
    if buckling_length is None:
        return buckling_length_factor * lengths
    bl = np.asarray(buckling_length, dtype=np.float64)
    if bl.ndim and bl.shape != lengths.shape:
        raise ValueError(f"buckling_length needs one value or {len(lengths)}, got {bl.shape}")
    return np.broadcast_to(bl, lengths.shape).astype(np.float64)


def size_members(structure: dict, *, grade="S355", section_kind="hot_finished", gamma_m0=1.0, gamma_m1=1.0,
                 buckling_length_factor=1.0, buckling_length=None, min_section=None, allowed_sections=None,
                 max_utilization=1.0, c_m=1.0, axial_force=None) -> dict:
    """Axial sizing: the lightest section per member carrying ``axial_force`` (default the Structure's)."""
    g = grade_properties(grade)
    cat = catalogue_for(grade, min_section, allowed_sections)
    L = _lengths(structure)
    N = np.asarray(structure["axial_force"] if axial_force is None else axial_force, dtype=np.float64)
    L_cr = _buckling_lengths(L, buckling_length_factor, buckling_length)
    alpha = BUCKLING_ALPHA[section_kind]
    U = utilization_table(N, np.zeros_like(N), L_cr, cat, E=g["E"], f_y=g["f_y"], alpha=alpha, gamma_m0=gamma_m0,
                          gamma_m1=gamma_m1, c_m=c_m)
    idx, ok = choose_sections(U, max_utilization)
    util = U[np.arange(len(idx)), idx]
    return sizing_record(idx, cat, L, util, g, L_cr=L_cr, alpha=alpha, gamma_m0=gamma_m0, gamma_m1=gamma_m1,
                         c_m=c_m, continuous_mass_kg=continuous_mass(N, L, g["density"], g["f_y"]),
                         extra={"n_insufficient": int((~ok).sum()), "mode": "axial"})


#: alpha_cr growth factor aimed at per stability round for the ULS combinations without second-order equilibrium
NO_EQUILIBRIUM_GROWTH = 1.25


def _grow_for_stiffness(idx, share, cat, ratio):
    """Stiffen members for a higher alpha_cr: member e needs ``I >= I_e ratio^w_e`` with the weight
    ``w_e = clip(sqrt(share_e / median share), 0.3, 1)``, ``share`` the member's part of the low buckling
    modes' strain energy (the sensitivity d alpha / alpha = share dI / I of a bending-governed mode);
    the lightest heavier section that reaches it is taken. Measured on the demo, uniform stiffening
    raised alpha_cr about like I (alpha ~ D^2.8 at fixed t), while single-mode greedy choices let the
    next mode take over. Returns the new index array."""
    share = np.asarray(share, dtype=np.float64)
    pos = share[share > 0]
    med = np.median(pos) if pos.size else 1.0
    w = np.clip(np.sqrt(np.maximum(share, 0) / med), 0.3, 1.0)
    I_target = cat["I"][idx] * ratio ** w
    ok = (cat["I"][None, :] >= I_target[:, None]) & (np.arange(len(cat["I"]))[None, :] >= idx[:, None])
    has = ok.any(axis=1)
    return np.where(has, ok.argmax(axis=1), len(cat["I"]) - 1).astype(idx.dtype)


def _partial_growth(prev, idx_new, cat, L, min_alpha_cr, check, history, steps: int = 4):
    """After a growth round from ``prev = (idx_old, analysis)`` to ``idx_new`` overshot alpha_cr: apply
    only the most effective changes (ranked by the old mode-energy share x relative I gain per kg),
    bisecting on their number (``steps`` buckling analyses by ``check(idx)``) for the smallest count that
    keeps alpha_cr >= 1.01 min_alpha_cr. Returns (idx, analysis) of the lightest accepted variant."""
    idx_old, d_old = prev
    changed = np.flatnonzero(idx_new != idx_old)
    gain = d_old["mode_energy"][changed] * (cat["I"][idx_new[changed]] / cat["I"][idx_old[changed]] - 1.0)
    cost = (cat["mass_per_m"][idx_new[changed]] - cat["mass_per_m"][idx_old[changed]]) * L[changed]
    order = changed[np.argsort(-(gain / np.maximum(cost, 1e-12)))]
    lo, hi = 0, len(order)
    best = (idx_new, None)
    for _ in range(steps):
        mid = (lo + hi) // 2
        if mid in (lo, hi):
            break
        j = idx_old.copy()
        j[order[:mid]] = idx_new[order[:mid]]
        dj = check(j)
        ok = dj["buckling_alpha_cr"] >= 1.01 * min_alpha_cr
        history.append({"phase": "partial growth", "mass_kg": float((cat["mass_per_m"][j] * L).sum()),
                        "alpha_cr": dj["buckling_alpha_cr"], "accepted": bool(ok)})
        if ok:
            hi, best = mid, (j, dj)
        else:
            lo = mid
    if best[1] is None:
        best = (idx_new, check(idx_new))
    return best


def _trim(idx, d, cat, min_alpha_cr, max_utilization, U2):
    """Lighter sections where they cost little stability: member e may drop to
    ``I >= I_e (1.02 min_alpha_cr / alpha_cr)^(1 - w_e)``, ``w_e = clip(share_e / median share, 0, 1)`` (members
    with at least the median share of the buckling modes' energy keep their stiffness) with a utilization <= 0.95
    max_utilization under the current second-order forces ``U2`` (m, ns). Returns the new index array."""
    share = np.asarray(d["mode_energy"], dtype=np.float64)
    pos = share[share > 0]
    med = np.median(pos) if pos.size else 1.0
    w = np.clip(np.maximum(share, 0) / med, 0.0, 1.0)
    f = min(1.0, 1.02 * min_alpha_cr / d["buckling_alpha_cr"])
    I_min = cat["I"][idx] * f ** (1.0 - w)
    ok = (cat["I"][None, :] >= I_min[:, None] * (1 - 1e-12)) & (U2 <= 0.95 * max_utilization) \
        & (np.arange(len(cat["I"]))[None, :] <= idx[:, None])
    has = ok.any(axis=1)
    return np.where(has, ok.argmax(axis=1), idx).astype(idx.dtype)


def _choose_monotone(U, limit, idx, cat):
    """Lightest section with U <= limit that is at least as heavy and as stiff (I) as the current one."""
    ok = (U <= limit) & (cat["I"][None, :] >= cat["I"][idx][:, None] * (1 - 1e-12)) \
        & (np.arange(U.shape[1])[None, :] >= idx[:, None])
    has = ok.any(axis=1)
    return np.where(has, ok.argmax(axis=1), idx), has


def size_iterative(structure: dict, *, grade="S355", section_kind="hot_finished", gamma_m0=1.0, gamma_m1=1.0,
                   buckling_length_factor=1.0, buckling_length=None, min_section=None, allowed_sections=None,
                   max_utilization=1.0, c_m=1.0, max_iterations=20, displacement_iterations=10,
                   displacement_limit_ratio=300.0, span=None, support_condition="pinned", load_cases=None,
                   panel_load_source="area_load", solver="auto", progress=None, design="combinations",
                   combinations=None, gamma_g=1.35, gamma_q=1.5, patterns=True, permanent_area_load=None,
                   stability=True, min_alpha_cr=3.0, n_sub=2, imperfection_ratio=300.0, imperfection_rule="span_ratio",
                   first_order_limit=10.0,
                   stability_iterations=40, trim_rounds=0, bracing="none", cable_pretension_ratio=0.15) -> dict:
    """Iterative sizing (module docstring): strength loop, then the displacement loop, then (with
    ``stability``) the stability loop.

    ``design``: ``"combinations"`` (default) checks the EN 1990 combinations of :mod:`nodes.loads`
    (or ``combinations``; ``load_cases`` are further basic cases); ``"load_cases"`` checks each of
    ``load_cases`` (format of :func:`nodes.fem.structure_load_cases`, unfactored) as before, first-order only.

    Stability loop (``design="combinations"`` and ``stability``), after the first-order loops: analyse
    with :func:`nodes.stability.design_check` (linear buckling per ULS combination, second-order forces
    with the equivalent imperfection, SLS second-order displacement); while the lowest alpha_cr is below
    ``min_alpha_cr`` stiffen the members with the largest share of the buckling mode's strain energy per
    kilogram (:func:`_grow_for_stiffness`); then grow the members that fail a check under the
    second-order forces (sections only grow, in mass and in I); then, while the SLS displacement exceeds
    the limit, lower the allowed utilization as in the displacement loop. Then up to ``trim_rounds``
    trim rounds (:func:`_trim`): lighter sections for the members with a small share of the modes'
    energy and spare utilization, kept only if every check still holds.

    ``bracing`` ``"one"``/``"both"``: tension-only pretensioned diagonal cables across the quads
    (:func:`bracing_cables`), analysed with the frame (slack ones dropped per combination), sized from
    :func:`nodes.sections.cable_catalogue` so that the largest ULS cable force is <= max_utilization F_Rd,
    pretension ``cable_pretension_ratio F_Rd``; cable mass in ``cable_mass_kg`` and in ``total_mass_kg``.

    Returns the Sizing record with extra fields ``iterations`` (strength rounds), ``displacement_rounds``,
    ``repair_rounds``, ``stability_rounds``, ``strength_stable``, ``converged`` (bool: the final analysis
    has max utilization <= max_utilization, the displacement within the limit and alpha_cr >= min_alpha_cr
    when checked), ``max_displacement``, ``displacement_limit`` (m), ``axial_energy_fraction`` (standard
    load case), ``mass_first_order_kg`` (after the first-order loops), ``alpha_cr_min``,
    ``combination_names``, ``alpha_cr`` (list per combination), ``governing_combination`` (m,),
    ``history`` (list of dicts per round).
    """
    from .stability import design_check

    if design not in ("combinations", "load_cases"):
        raise ValueError(f"design must be 'combinations' or 'load_cases', got {design!r}")
    g = grade_properties(grade)
    cat = catalogue_for(grade, min_section, allowed_sections)
    L = _lengths(structure)
    N0 = np.asarray(structure["axial_force"], dtype=np.float64)
    L_cr = _buckling_lengths(L, buckling_length_factor, buckling_length)
    alpha = BUCKLING_ALPHA[section_kind]
    kw = {"E": g["E"], "f_y": g["f_y"], "alpha": alpha, "gamma_m0": gamma_m0, "gamma_m1": gamma_m1, "c_m": c_m}
    cm = continuous_mass(N0, L, g["density"], g["f_y"])
    rec_kw = {"L_cr": L_cr, "alpha": alpha, "gamma_m0": gamma_m0, "gamma_m1": gamma_m1, "c_m": c_m, "continuous_mass_kg": cm}
    fem_kw = {"support_condition": support_condition, "load_cases": load_cases, "panel_load_source": panel_load_source,
              "displacement_limit_ratio": displacement_limit_ratio, "span": span, "solver": solver}
    dc_kw = dict(fem_kw, combinations=combinations, gamma_g=gamma_g, gamma_q=gamma_q, patterns=patterns,
                 permanent_area_load=permanent_area_load, n_sub=n_sub, imperfection_ratio=imperfection_ratio,
                 imperfection_rule=imperfection_rule, first_order_limit=first_order_limit)
    m = len(L)
    V = np.asarray(structure["V"], dtype=np.float64)
    cables = bracing_cables(structure, bracing)
    ccat = cable_catalogue()
    cj = np.zeros(len(cables), dtype=np.int64)

    def rec_of(idx, util=None):
        return sizing_record(idx, cat, L, np.zeros(m) if util is None else util, g, **rec_kw,
                             extra=cable_fields(V, cables, cj, ccat, cable_pretension_ratio) if len(cables) else None)

    def resize_cables(d):
        """Cables only grow: the lightest with max ULS force <= max_utilization F_Rd."""
        nonlocal cj
        if not len(cables) or d.get("cable_axial_force") is None:
            return False
        Nc = d["cable_axial_force"][d["uls"]]
        Nc = Nc[np.all(np.isfinite(Nc), axis=1)]          # combinations without second-order equilibrium: skip
        if not len(Nc):
            return False
        Nmax = Nc.max(axis=0)
        need = np.searchsorted(ccat["F_Rd"] * max_utilization, Nmax)
        new = np.maximum(cj, np.minimum(need, len(ccat["F_Rd"]) - 1))
        changed = not np.array_equal(new, cj)
        cj = new
        return changed

    U0 = utilization_table(N0, np.zeros(m), L_cr, cat, **kw)
    idx, _ = choose_sections(U0, max_utilization)
    history = []

    def table(Nc, Mc):
        with np.errstate(invalid="ignore"):
            T = np.max([utilization_table(Nc[c], Mc[c], L_cr, cat, **kw) for c in range(Nc.shape[0])], axis=0)
        return np.where(np.isnan(T), np.inf, T)

    def analyse(idx):
        rec = rec_of(idx)
        if design == "load_cases":
            r = frame_check(structure, rec, **fem_kw)
            return r, table(r["axial_force_cases"], r["moment_max"])
        d = design_check(structure, rec, stability=False, **dc_kw)
        if resize_cables(d):
            d = design_check(structure, rec_of(idx), stability=False, **dc_kw)
        u = d["uls"]
        return d, table(d["axial_force_combinations"][u], d["moment_combinations"][u])

    util_limit = max_utilization
    rounds = 0
    stable = False
    for it in range(max_iterations):
        r, U = analyse(idx)
        monotone = it >= max_iterations // 2
        new, _ = choose_sections(U, util_limit, at_least=idx if monotone else None)
        changed = int((new != idx).sum())
        history.append({"phase": "strength", "mass_kg": float((cat["mass_per_m"][idx] * L).sum()),
                        "max_utilization": float(r["utilization"].max()), "max_displacement": r["max_displacement"],
                        "changed": changed})
        if progress:
            progress(f"strength round {it + 1}", changed=changed, max_utilization=float(r["utilization"].max()))
        rounds = it + 1
        if changed == 0:
            stable = True
            break
        idx = new
    if not stable:
        r, U = analyse(idx)
    disp_rounds = repair_rounds = 0
    for _ in range(displacement_iterations + max_iterations):
        disp_ok = r["max_displacement"] <= r["displacement_limit"]
        strength_ok = r["utilization"].max() <= max_utilization + 1e-12
        if disp_ok and strength_ok:
            break
        if not disp_ok:
            if disp_rounds == displacement_iterations:
                break
            util_limit *= 0.98 * r["displacement_limit"] / r["max_displacement"]
            disp_rounds += 1
            phase = "displacement"
        else:  # forces moved to the stiffened members: grow the overstressed ones (sections only grow)
            if repair_rounds == max_iterations:
                break
            repair_rounds += 1
            phase = "strength repair"
        new, _ = choose_sections(U, util_limit, at_least=idx)
        changed = int((new != idx).sum())
        if changed == 0:
            break  # nothing left to grow (the heaviest allowed sections are reached)
        idx = new
        r, U = analyse(idx)
        history.append({"phase": phase, "mass_kg": float((cat["mass_per_m"][idx] * L).sum()),
                        "max_utilization": float(r["utilization"].max()), "max_displacement": r["max_displacement"],
                        "changed": changed, "utilization_limit": util_limit})
        if progress:
            progress(f"{phase} round", max_displacement=r["max_displacement"],
                     max_utilization=float(r["utilization"].max()))
    mass_first = float((cat["mass_per_m"][idx] * L).sum())
    if len(cables):
        mass_first += cable_fields(V, cables, cj, ccat, cable_pretension_ratio)["cable_mass_kg"]
    stab_rounds = 0
    alpha_ok = True
    extra = {}
    if design == "combinations" and stability:
        v0 = None
        prev = None
        a_vec = None
        partial_done = False
        for k in range(stability_iterations + 1):
            rec = rec_of(idx)
            a_only = k < stability_iterations and history and history[-1].get("alpha_cr", np.inf) < min_alpha_cr
            # buckling-only rounds analyse the combinations whose alpha_cr was within 25 % of the lowest
            # (the full round after them analyses every one)
            few = None
            if a_only and a_vec is not None:
                few = np.isfinite(a_vec) & (a_vec <= 1.25 * np.nanmin(a_vec))
            d = design_check(structure, rec, stability=True, v0=v0, forces=not a_only, buckling_for=few, **dc_kw)
            if few is None:
                a_vec = np.where(d["uls"], d["alpha_cr"][:, 0], np.nan)
            v0 = {**(v0 or {}), **d["modes_full"]}
            a_min = d["buckling_alpha_cr"]
            alpha_ok = bool(a_min >= min_alpha_cr)
            util_ok = bool(d["utilization"].max() <= max_utilization + 1e-12)
            if not a_only and resize_cables(d):
                util_ok = False  # the cables grew: analyse again
            disp_ok = bool(d["max_displacement"] <= d["displacement_limit"])
            history.append({"phase": "stability", "mass_kg": float((cat["mass_per_m"][idx] * L).sum()),
                            "alpha_cr": a_min, "max_utilization": float(d["utilization"].max()) if not a_only else None,
                            "max_displacement": d["max_displacement"] if not a_only else None})
            if progress:
                progress(f"stability round {k + 1}", alpha_cr=a_min)
            if a_only and alpha_ok and prev is not None and a_min > 1.1 * min_alpha_cr and not partial_done:
                partial_done = True
                # the last growth overshot: take only its most effective part (bisection on the count)
                idx, d = _partial_growth(prev, idx, cat, L, min_alpha_cr, lambda j: design_check(
                    structure, rec_of(j), stability=True, v0=v0,
                    forces=False, buckling_for=few, **dc_kw), history)
                a_min = d["buckling_alpha_cr"]
                prev = None
            if a_only and alpha_ok:
                continue  # alpha reached: the next round computes the second-order forces
            if (alpha_ok and util_ok and disp_ok) or k == stability_iterations:
                r = d
                break
            stab_rounds += 1
            prev = None
            if not alpha_ok:
                ratio = min(1.05 * min_alpha_cr / a_min, 4.0)
                new = _grow_for_stiffness(idx, d["mode_energy"], cat, ratio)
                prev = (idx, d)
                if len(cables) and d.get("cable_mode_energy") is not None:
                    # cables stiffen the grid in its plane: grow them by their share of the modes' energy too
                    # (axial stiffness ~ A), weights relative to the tubes' median share
                    sh_t = d["mode_energy"][d["mode_energy"] > 0]
                    med = np.median(sh_t) if sh_t.size else 1.0
                    w = np.clip(np.sqrt(np.maximum(d["cable_mode_energy"], 0) / med), 0.0, 1.0)
                    A_target = ccat["A"][cj] * ratio ** w
                    cj = np.maximum(cj, np.minimum(np.searchsorted(ccat["A"], A_target * (1 - 1e-12)),
                                                   len(ccat["A"]) - 1))
            else:
                # ULS combinations without a second-order equilibrium (inf forces: the imperfect structure's
                # limit point lies below the design load) give no forces to size for: stiffen by their
                # modes' energy as for a low alpha_cr, and size for the other combinations' forces
                no_eq = d["uls"] & ~np.all(np.isfinite(d["axial_force_combinations"]), axis=1)
                use = d["uls"] & ~no_eq
                limit = max_utilization
                if util_ok and not disp_ok:
                    util_limit *= 0.98 * d["displacement_limit"] / d["max_displacement"]
                    limit = util_limit
                if use.any():
                    new, _ = _choose_monotone(table(d["axial_force_combinations"][use], d["moment_combinations"][use]),
                                              limit, idx, cat)
                else:
                    new = idx.copy()
                if no_eq.any():
                    new = np.maximum(new, _grow_for_stiffness(idx, d["mode_energy_combinations"][no_eq].max(axis=0),
                                                              cat, NO_EQUILIBRIUM_GROWTH))
                if not util_ok:  # members whose forces cannot be carried by any section: stiffen globally
                    new = np.maximum(new, idx)
            if np.array_equal(new, idx):
                r = d
                break
            idx = new
        trimmed = 0
        if alpha_ok and r["utilization"].max() <= max_utilization + 1e-12 \
                and r["max_displacement"] <= r["displacement_limit"]:
            for _ in range(trim_rounds):
                new = _trim(idx, r, cat, min_alpha_cr, max_utilization,
                            table(r["axial_force_combinations"][r["uls"]], r["moment_combinations"][r["uls"]]))
                if np.array_equal(new, idx):
                    break
                d = design_check(structure, rec_of(new), stability=True,
                                 v0=r["modes_full"], **dc_kw)
                feasible = (d["buckling_alpha_cr"] >= min_alpha_cr and d["utilization"].max() <= max_utilization + 1e-12
                            and d["max_displacement"] <= d["displacement_limit"])
                history.append({"phase": "trim", "mass_kg": float((cat["mass_per_m"][new] * L).sum()),
                                "alpha_cr": d["buckling_alpha_cr"], "max_utilization": float(d["utilization"].max()),
                                "max_displacement": d["max_displacement"], "accepted": bool(feasible)})
                if progress:
                    progress("trim round", alpha_cr=d["buckling_alpha_cr"], accepted=bool(feasible))
                if not feasible:
                    break
                idx, r = new, d
                trimmed += 1
        extra = {"alpha_cr_min": float(r["buckling_alpha_cr"]), "combination_names": r["combination_names"],
                 "trim_rounds": trimmed,
                 "alpha_cr": [float(x) for x in r["alpha_cr"][:, 0]],
                 "governing_combination": r["governing_combination"],
                 "utilization_first_order": r["utilization_first_order"]}
    util = r["utilization"]
    converged = bool(util.max() <= max_utilization + 1e-12 and r["max_displacement"] <= r["displacement_limit"]
                     and alpha_ok)
    if len(cables) and r.get("cable_utilization") is not None:
        extra["cable_utilization"] = r["cable_utilization"]
        extra["cable_slack_fraction"] = [float(1 - a.mean()) for a in r["cable_active"]]
        converged = converged and bool(np.max(r["cable_utilization"]) <= max_utilization + 1e-9)
    std = frame_check(structure, rec_of(idx, util), **dict(fem_kw, load_cases=None))
    extra.update({
        "mode": "iterative", "iterations": rounds, "displacement_rounds": disp_rounds,
        "repair_rounds": repair_rounds, "stability_rounds": stab_rounds, "strength_stable": stable,
        "converged": converged, "max_displacement": float(r["max_displacement"]),
        "displacement_limit": float(r["displacement_limit"]), "mass_first_order_kg": mass_first,
        "axial_energy_fraction": float(std["axial_energy_fraction"]), "history": history,
        "n_insufficient": int((util > max_utilization + 1e-12).sum()), "design": design})
    rec = rec_of(idx, util)
    rec.update(extra)
    if len(cables):
        rec["mass_tubes_kg"] = rec["total_mass_kg"]
        rec["total_mass_kg"] = rec["total_mass_kg"] + rec["cable_mass_kg"]
    return rec


class MemberSizing(Node):
    type_id = "MemberSizing"
    version = 3
    # inf: a class-4 (inadmissible) section; nan: alpha_cr of a combination without compression (SLS) and
    # the history of a round that was not analysed
    allow_nonfinite = ("sizing.utilization", "sizing.alpha_cr", "sizing.history")
    doc = """Steel circular hollow sections per member (EN 10210/10219 sizes, EN 1993-1-1 checks), the lightest
    that carries the member's force (paper section 3.3 step 3); 'iterative' mode resizes with a rigid-jointed
    frame analysis until utilization <= 1 and the displacement limit holds (paper Fig. 12, Karamba's loop), for
    the EN 1990 load combinations, with the stability design (alpha_cr >= min_alpha_cr, second-order forces
    with an equivalent imperfection) by default."""
    inputs = {"structure": Input("Structure", doc="members with axial forces (tension positive), faces, supports")}
    outputs = {"sizing": Output("Sizing", doc="section, utilization and mass per member, total mass")}
    params = {
        "mode": Param("str", default="axial", choices=("axial", "iterative"), unit="",
                      doc="'axial': from the Structure's axial forces; 'iterative': resize with FEM (Fig. 12)"),
        "grade": Param("str", default="S355", choices=tuple(GRADES), unit="", doc="steel grade (f_y for t <= 40 mm)"),
        "section_kind": Param("str", default="hot_finished", choices=tuple(BUCKLING_ALPHA), unit="",
                              doc="hot finished (EN 10210, buckling curve a) or cold formed (EN 10219, curve c)"),
        "gamma_m0": Param("float", default=1.0, min=1.0, max=2.0, unit="1", doc="partial factor, cross-section"),
        "gamma_m1": Param("float", default=1.0, min=1.0, max=2.0, unit="1", doc="partial factor, member buckling"),
        "buckling_length_factor": Param("float", default=1.0, min=0.1, max=10.0, unit="1",
                                        doc="buckling length = factor x member length"),
        "buckling_length": Param("number_or_array", default=None, min=0.0, unit="m",
                                 doc="buckling length(s), overrides the factor: one value or one per member"),
        "c_m": Param("float", default=1.0, min=0.4, max=1.0, unit="1",
                     doc="equivalent uniform moment factor C_m of the bending-buckling interaction (1: conservative)"),
        "max_utilization": Param("float", default=1.0, min=0.05, max=2.0, unit="1", doc="allowed utilization"),
        "min_section": Param("str", default=None, unit="", doc="lightest section allowed, e.g. 'CHS 48.3x3.2'"),
        "allowed_sections": Param("array", default=None, unit="", doc="names of the allowed sections (default: all)"),
        "displacement_limit_ratio": Param("float", default=300.0, min=1.0, unit="1",
                                          doc="iterative: maximum displacement <= span / ratio"),
        "span": Param("float", default=None, min=0.0, unit="m",
                      doc="span for the displacement limit (default: shorter side of the xy bounding box)"),
        "max_iterations": Param("int", default=20, min=1, max=200, unit="1", doc="iterative: strength rounds"),
        "displacement_iterations": Param("int", default=10, min=0, max=100, unit="1",
                                         doc="iterative: displacement rounds"),
        "support_condition": Param("str", default="pinned", choices=("pinned", "fixed"), unit="",
                                   doc="iterative: supports of the frame analysis"),
        "load_cases": Param("json", default=None, unit="", doc="iterative: " + LOAD_CASES_DOC),
        "panel_load_source": Param("str", default="area_load", choices=("area_load", "vertex_load"), unit="",
                                   doc="iterative: panel load from the area load or from the Structure's vertex_load"),
        "stability_iterations": Param("int", default=40, min=0, max=500, unit="1",
                                      doc="iterative: rounds of the stability design"),
        "bracing": Param("str", default="none", choices=("none", "one", "both"), unit="",
                         doc="iterative: tension-only pretensioned diagonal cables across the quads (one or both "
                             "diagonals), sized from the spiral-strand catalogue (nodes/sections.py)"),
        "cable_pretension_ratio": Param("float", default=0.15, min=0.0, max=0.8, unit="1",
                                        doc="iterative: cable pretension = ratio x the cable's design resistance F_Rd"),
        "trim_rounds": Param("int", default=0, min=0, max=50, unit="1",
                             doc="iterative: rounds that try lighter sections after the stability design"),
        **{k: Param(p.type, default=p.default, min=p.min, max=p.max, choices=p.choices, unit=p.unit,
                    doc="iterative: " + p.doc) for k, p in stability_params().items()},
    }

    def run(self, ctx, structure, mode, grade, section_kind, gamma_m0, gamma_m1, buckling_length_factor,
            buckling_length, c_m, max_utilization, min_section, allowed_sections, displacement_limit_ratio, span,
            max_iterations, displacement_iterations, support_condition, load_cases, panel_load_source,
            stability_iterations, bracing, cable_pretension_ratio, trim_rounds, combinations, gamma_g, gamma_q, pattern_loads, permanent_area_load_n_per_m2,
            stability, min_alpha_cr, elements_per_member, imperfection_ratio, imperfection_rule, first_order_limit):
        common = {"grade": grade, "section_kind": section_kind, "gamma_m0": gamma_m0, "gamma_m1": gamma_m1,
                      "buckling_length_factor": buckling_length_factor, "buckling_length": buckling_length,
                      "min_section": min_section, "allowed_sections": allowed_sections, "max_utilization": max_utilization,
                      "c_m": c_m}
        if "axial_force" not in structure:
            raise NodeError("the structure has no axial_force", input="structure")
        try:
            if mode == "axial":
                rec = size_members(structure, **common)
            else:
                rec = size_iterative(structure, **common, max_iterations=max_iterations,
                                     displacement_iterations=displacement_iterations,
                                     displacement_limit_ratio=displacement_limit_ratio, span=span,
                                     support_condition=support_condition, load_cases=load_cases,
                                     panel_load_source=panel_load_source, progress=ctx.progress,
                                     combinations=combinations, gamma_g=gamma_g, gamma_q=gamma_q,
                                     patterns=pattern_loads, permanent_area_load=permanent_area_load_n_per_m2,
                                     stability=stability, min_alpha_cr=min_alpha_cr, n_sub=elements_per_member,
                                     imperfection_ratio=imperfection_ratio, imperfection_rule=imperfection_rule,
                                     first_order_limit=first_order_limit, stability_iterations=stability_iterations, trim_rounds=trim_rounds,
                                     bracing=bracing, cable_pretension_ratio=cable_pretension_ratio)
        except MechanismError as e:
            raise NodeError(str(e), input="structure") from None
        except LoadCaseError as e:
            msg = str(e)
            raise NodeError(msg, param="combinations" if "combination" in msg else "load_cases") from None
        except ValueError as e:
            msg = str(e)
            param = ("min_section" if "min_section" in msg else "allowed_sections" if "sections" in msg
                     else "buckling_length" if "buckling_length" in msg else None)
            if param is None:
                raise NodeError(msg, input="structure") from None
            raise NodeError(msg, param=param) from None
        metrics = {
            "total_mass_kg": rec["total_mass_kg"], "continuous_mass_kg": rec["continuous_mass_kg"],
            "mass_ratio": rec["total_mass_kg"] / rec["continuous_mass_kg"] if rec["continuous_mass_kg"] > 0 else None,
            "max_utilization": float(np.max(rec["utilization"])) if len(rec["utilization"]) else 0.0,
            "n_members": len(rec["section"]), "n_sections_used": len(np.unique(rec["section"])),
            "n_insufficient": rec["n_insufficient"], "mode": mode,
        }
        plan = plan_area(structure) if len(structure.get("face_offsets", [])) > 1 else 0.0
        metrics["kg_per_m2"] = rec["total_mass_kg"] / plan if plan > 0 else None
        if mode == "iterative":
            metrics.update({k: rec[k] for k in ("iterations", "displacement_rounds", "stability_rounds", "converged",
                                                "max_displacement", "displacement_limit", "axial_energy_fraction",
                                                "mass_first_order_kg")})
            metrics["mass_increase_vs_first_order"] = rec["total_mass_kg"] / rec["mass_first_order_kg"] - 1.0
            if "cable_mass_kg" in rec:
                metrics.update({"cable_mass_kg": rec["cable_mass_kg"], "tube_mass_kg": rec["mass_tubes_kg"],
                                "n_cables": len(rec["cable_edges"])})
            if "alpha_cr_min" in rec:
                metrics["alpha_cr_min"] = rec["alpha_cr_min"]
                metrics["alpha_cr"] = dict(zip([n for n in rec["combination_names"]], rec["alpha_cr"]))
            if not rec["converged"]:
                ctx.warn(f"iterative sizing not converged: max utilization {metrics['max_utilization']:.3g}, "
                         f"displacement {rec['max_displacement']:.4g} m (limit {rec['displacement_limit']:.4g} m)"
                         + (f", alpha_cr {rec['alpha_cr_min']:.3g} (min {min_alpha_cr:g})" if "alpha_cr_min" in rec else ""))
        return {"sizing": rec}, metrics
