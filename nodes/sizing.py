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

from dataclasses import dataclass

import numpy as np

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output
from nodegraph.options import option

from . import records  # noqa: F401  (registers the record port types)
from .fem import (
    FRAME_CHECK_KEYS,
    LOAD_CASES_DOC,
    LoadCaseError,
    MechanismError,
    design_kwargs,
    design_option,
    frame_check,
    plan_area,
)
from .sections import (
    BUCKLING_ALPHA,
    GRADES,
    bending_modulus,
    cable_catalogue,
    grade_properties,
    load_chs_catalogue,
    member_utilization,
    section_class,
)

__all__ = [
    "MemberSizing",
    "MemberSizingOptions",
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


@dataclass(frozen=True)
class MemberSizingOptions:
    """The MemberSizing node's parameters (settings of :func:`size_members` and :func:`size_iterative`)."""

    mode: str = option("axial", choices=("axial", "iterative"), unit="",
                       doc="'axial': from the Structure's axial forces; 'iterative': resize with FEM (Fig. 12)")
    grade: str = option("S355", choices=tuple(GRADES), unit="", doc="steel grade (f_y for t <= 40 mm)")
    section_kind: str = option("hot_finished", choices=tuple(BUCKLING_ALPHA), unit="",
                               doc="hot finished (EN 10210, buckling curve a) or cold formed (EN 10219, curve c)")
    gamma_m0: float = option(1.0, min=1.0, max=2.0, unit="1", doc="partial factor, cross-section")
    gamma_m1: float = option(1.0, min=1.0, max=2.0, unit="1", doc="partial factor, member buckling")
    buckling_length_factor: float = option(1.0, min=0.1, max=10.0, unit="1",
                                           doc="buckling length = factor x member length")
    buckling_length: float | None = option(None, type="number_or_array", min=0.0, unit="m",
                                           doc="buckling length(s), overrides the factor: one value or one per member")
    c_m: float = option(1.0, min=0.4, max=1.0, unit="1", doc="equivalent uniform moment factor C_m of the "
                        "bending-buckling interaction (1: conservative)")
    max_utilization: float = option(1.0, min=0.05, max=2.0, unit="1", doc="allowed utilization")
    min_section: str | None = option(None, unit="", doc="lightest section allowed, e.g. 'CHS 48.3x3.2'")
    allowed_sections: list | None = option(None, type="array", unit="",
                                           doc="names of the allowed sections (default: all)")
    displacement_limit_ratio: float = option(300.0, min=1.0, unit="1",
                                             doc="iterative: maximum displacement <= span / ratio")
    span: float | None = option(None, min=0.0, unit="m",
                                doc="span for the displacement limit (default: shorter side of the xy bounding box)")
    max_iterations: int = option(20, min=1, max=200, unit="1", doc="iterative: strength rounds")
    displacement_iterations: int = option(10, min=0, max=100, unit="1", doc="iterative: displacement rounds")
    support_condition: str = option("pinned", choices=("pinned", "fixed"), unit="",
                                    doc="iterative: supports of the frame analysis")
    load_cases: list | None = option(None, type="json", unit="", doc="iterative: " + LOAD_CASES_DOC)
    panel_load_source: str = option("area_load", choices=("area_load", "vertex_load"), unit="",
                                    doc="iterative: panel load from the area load or from the Structure's vertex_load")
    stability_iterations: int = option(40, min=0, max=500, unit="1", doc="iterative: rounds of the stability design")
    bracing: str = option("none", choices=("none", "one", "both"), unit="",
                          doc="iterative: tension-only pretensioned diagonal cables across the quads (one or both "
                              "diagonals), sized from the spiral-strand catalogue (nodes/sections.py)")
    cable_pretension_ratio: float = option(0.15, min=0.0, max=0.8, unit="1", doc="iterative: cable pretension = "
                                           "ratio x the cable's design resistance F_Rd")
    trim_rounds: int = option(0, min=0, max=50, unit="1",
                              doc="iterative: rounds that try lighter sections after the stability design")
    combinations: list | None = design_option("combinations", "iterative: ")
    gamma_g: float = design_option("gamma_g", "iterative: ")
    gamma_q: float = design_option("gamma_q", "iterative: ")
    pattern_loads: bool = design_option("pattern_loads", "iterative: ")
    permanent_area_load_n_per_m2: float | None = design_option("permanent_area_load_n_per_m2", "iterative: ")
    stability: bool = design_option("stability", "iterative: ")
    min_alpha_cr: float = design_option("min_alpha_cr", "iterative: ")
    elements_per_member: int = design_option("elements_per_member", "iterative: ")
    imperfection_ratio: float = design_option("imperfection_ratio", "iterative: ")
    imperfection_rule: str = design_option("imperfection_rule", "iterative: ")
    first_order_limit: float = design_option("first_order_limit", "iterative: ")


def _ec3_kw(opts: MemberSizingOptions, g: dict) -> dict:
    """The keyword arguments of :func:`utilization_table` (EN 1993-1-1 member check) for grade ``g``."""
    return {"E": g["E"], "f_y": g["f_y"], "alpha": BUCKLING_ALPHA[opts.section_kind], "gamma_m0": opts.gamma_m0,
            "gamma_m1": opts.gamma_m1, "c_m": opts.c_m}


def size_members(structure: dict, opts: MemberSizingOptions = MemberSizingOptions(), axial_force=None) -> dict:
    """Axial sizing: the lightest section per member carrying ``axial_force`` (default the Structure's);
    settings ``opts`` (:class:`MemberSizingOptions`, the iterative-only fields unused)."""
    g = grade_properties(opts.grade)
    cat = catalogue_for(opts.grade, opts.min_section, opts.allowed_sections)
    L = _lengths(structure)
    N = np.asarray(structure["axial_force"] if axial_force is None else axial_force, dtype=np.float64)
    L_cr = _buckling_lengths(L, opts.buckling_length_factor, opts.buckling_length)
    kw = _ec3_kw(opts, g)
    U = utilization_table(N, np.zeros_like(N), L_cr, cat, **kw)
    idx, ok = choose_sections(U, opts.max_utilization)
    util = U[np.arange(len(idx)), idx]
    return sizing_record(idx, cat, L, util, g, L_cr=L_cr, alpha=kw["alpha"], gamma_m0=opts.gamma_m0,
                         gamma_m1=opts.gamma_m1, c_m=opts.c_m,
                         continuous_mass_kg=continuous_mass(N, L, g["density"], g["f_y"]),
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


class _IterativeSizing:
    """The fixed data of one :func:`size_iterative` run (catalogue, members, cables, analysis settings) and
    its changing state: the cable sections ``cj`` and the ``history`` of rounds."""

    def __init__(self, structure: dict, opts: MemberSizingOptions, solver: str, progress, design: str):
        self.structure, self.opts, self.progress, self.design = structure, opts, progress, design
        self.g = grade_properties(opts.grade)
        self.cat = catalogue_for(opts.grade, opts.min_section, opts.allowed_sections)
        self.L = _lengths(structure)
        self.N0 = np.asarray(structure["axial_force"], dtype=np.float64)
        self.L_cr = _buckling_lengths(self.L, opts.buckling_length_factor, opts.buckling_length)
        self.kw = _ec3_kw(opts, self.g)
        self.rec_kw = {"L_cr": self.L_cr, "alpha": self.kw["alpha"], "gamma_m0": opts.gamma_m0,
                       "gamma_m1": opts.gamma_m1, "c_m": opts.c_m,
                       "continuous_mass_kg": continuous_mass(self.N0, self.L, self.g["density"], self.g["f_y"])}
        self.dc_kw = dict(design_kwargs(opts), solver=solver)
        self.fem_kw = {k: self.dc_kw[k] for k in (*FRAME_CHECK_KEYS, "solver")}
        self.V = np.asarray(structure["V"], dtype=np.float64)
        self.cables = bracing_cables(structure, opts.bracing)
        self.ccat = cable_catalogue()
        self.cj = np.zeros(len(self.cables), dtype=np.int64)
        self.history = []

    def mass(self, idx) -> float:
        """Tube mass (kg) of the sections ``idx``."""
        return float((self.cat["mass_per_m"][idx] * self.L).sum())

    def cable_fields(self) -> dict:
        return cable_fields(self.V, self.cables, self.cj, self.ccat, self.opts.cable_pretension_ratio)

    def rec_of(self, idx, util=None) -> dict:
        """The Sizing record of the sections ``idx`` (and the current cables)."""
        return sizing_record(idx, self.cat, self.L, np.zeros(len(self.L)) if util is None else util, self.g,
                             **self.rec_kw, extra=self.cable_fields() if len(self.cables) else None)

    def resize_cables(self, d) -> bool:
        """Cables only grow: the lightest with max ULS force <= max_utilization F_Rd. True if one changed."""
        if not len(self.cables) or d.get("cable_axial_force") is None:
            return False
        Nc = d["cable_axial_force"][d["uls"]]
        Nc = Nc[np.all(np.isfinite(Nc), axis=1)]          # combinations without second-order equilibrium: skip
        if not len(Nc):
            return False
        need = np.searchsorted(self.ccat["F_Rd"] * self.opts.max_utilization, Nc.max(axis=0))
        new = np.maximum(self.cj, np.minimum(need, len(self.ccat["F_Rd"]) - 1))
        changed = not np.array_equal(new, self.cj)
        self.cj = new
        return changed

    def grow_cables(self, d, ratio: float) -> None:
        """Cables stiffen the grid in its plane: grow them by their share of the buckling modes' energy
        (axial stiffness ~ A), weights relative to the tubes' median share (as :func:`_grow_for_stiffness`)."""
        sh_t = d["mode_energy"][d["mode_energy"] > 0]
        med = np.median(sh_t) if sh_t.size else 1.0
        w = np.clip(np.sqrt(np.maximum(d["cable_mode_energy"], 0) / med), 0.0, 1.0)
        A_target = self.ccat["A"][self.cj] * ratio ** w
        self.cj = np.maximum(self.cj, np.minimum(np.searchsorted(self.ccat["A"], A_target * (1 - 1e-12)),
                                                 len(self.ccat["A"]) - 1))

    def table(self, Nc, Mc) -> np.ndarray:
        """(m, ns) envelope of the utilization of every section over the force sets Nc, Mc (nc, m)."""
        with np.errstate(invalid="ignore"):
            T = np.max([utilization_table(Nc[c], Mc[c], self.L_cr, self.cat, **self.kw) for c in range(Nc.shape[0])],
                       axis=0)
        return np.where(np.isnan(T), np.inf, T)

    def uls_table(self, d) -> np.ndarray:
        return self.table(d["axial_force_combinations"][d["uls"]], d["moment_combinations"][d["uls"]])

    def check(self, idx, **kw) -> dict:
        """:func:`nodes.stability.design_check` of the sections ``idx``."""
        from .stability import design_check

        return design_check(self.structure, self.rec_of(idx), **self.dc_kw, **kw)

    def analyse(self, idx) -> tuple[dict, np.ndarray]:
        """First-order analysis of the sections ``idx`` and the utilization table of its forces."""
        if self.design == "load_cases":
            r = frame_check(self.structure, self.rec_of(idx), **self.fem_kw)
            return r, self.table(r["axial_force_cases"], r["moment_max"])
        d = self.check(idx, stability=False)
        if self.resize_cables(d):
            d = self.check(idx, stability=False)
        return d, self.uls_table(d)

    def report(self, message: str, **values) -> None:
        if self.progress:
            self.progress(message, **values)


def _strength_rounds(s: _IterativeSizing, idx):
    """The strength loop: each member gets the lightest section with utilization <= max_utilization under
    the current forces, until no section changes (sections only grow after max_iterations // 2 rounds).
    Returns (idx, analysis, table, rounds, stable)."""
    max_iterations = s.opts.max_iterations
    rounds, stable = 0, False
    for it in range(max_iterations):
        r, U = s.analyse(idx)
        monotone = it >= max_iterations // 2
        new, _ = choose_sections(U, s.opts.max_utilization, at_least=idx if monotone else None)
        changed = int((new != idx).sum())
        s.history.append({"phase": "strength", "mass_kg": s.mass(idx), "max_utilization": float(r["utilization"].max()),
                          "max_displacement": r["max_displacement"], "changed": changed})
        s.report(f"strength round {it + 1}", changed=changed, max_utilization=float(r["utilization"].max()))
        rounds = it + 1
        if changed == 0:
            stable = True
            break
        idx = new
    if not stable:
        r, U = s.analyse(idx)
    return idx, r, U, rounds, stable


def _displacement_rounds(s: _IterativeSizing, idx, r, U):
    """The displacement loop: while the displacement exceeds the limit, lower the allowed utilization by
    0.98 limit / displacement and resize (sections only grow); grow members overstressed by the moved forces
    (repair rounds). Returns (idx, analysis, utilization limit, displacement rounds, repair rounds)."""
    max_utilization, max_iterations = s.opts.max_utilization, s.opts.max_iterations
    util_limit = max_utilization
    disp_rounds = repair_rounds = 0
    for _ in range(s.opts.displacement_iterations + max_iterations):
        disp_ok = r["max_displacement"] <= r["displacement_limit"]
        strength_ok = r["utilization"].max() <= max_utilization + 1e-12
        if disp_ok and strength_ok:
            break
        if not disp_ok:
            if disp_rounds == s.opts.displacement_iterations:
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
        r, U = s.analyse(idx)
        u_max = float(r["utilization"].max())
        s.history.append({"phase": phase, "mass_kg": s.mass(idx), "max_utilization": u_max,
                          "max_displacement": r["max_displacement"], "changed": changed,
                          "utilization_limit": util_limit})
        s.report(f"{phase} round", max_displacement=r["max_displacement"], max_utilization=u_max)
    return idx, r, util_limit, disp_rounds, repair_rounds


def _stability_growth(s: _IterativeSizing, idx, d, ok: dict, util_limit: float):
    """One growth step of the stability loop from the analysis ``d``: stiffen for alpha_cr (``ok["alpha"]``
    false), else resize for the second-order forces and (``ok["disp"]`` false) the displacement limit.
    Returns (new idx, prev = (idx, d) after a stiffness growth else None, utilization limit)."""
    opts = s.opts
    if not ok["alpha"]:
        ratio = min(1.05 * opts.min_alpha_cr / d["buckling_alpha_cr"], 4.0)
        new = _grow_for_stiffness(idx, d["mode_energy"], s.cat, ratio)
        if len(s.cables) and d.get("cable_mode_energy") is not None:
            s.grow_cables(d, ratio)
        return new, (idx, d), util_limit
    # ULS combinations without a second-order equilibrium (inf forces: the imperfect structure's limit point
    # lies below the design load) give no forces to size for: stiffen by their modes' energy as for a low
    # alpha_cr, and size for the other combinations' forces
    no_eq = d["uls"] & ~np.all(np.isfinite(d["axial_force_combinations"]), axis=1)
    use = d["uls"] & ~no_eq
    limit = opts.max_utilization
    if ok["util"] and not ok["disp"]:
        util_limit *= 0.98 * d["displacement_limit"] / d["max_displacement"]
        limit = util_limit
    if use.any():
        new, _ = _choose_monotone(s.table(d["axial_force_combinations"][use], d["moment_combinations"][use]),
                                  limit, idx, s.cat)
    else:
        new = idx.copy()
    if no_eq.any():
        new = np.maximum(new, _grow_for_stiffness(idx, d["mode_energy_combinations"][no_eq].max(axis=0), s.cat,
                                                  NO_EQUILIBRIUM_GROWTH))
    if not ok["util"]:  # members whose forces cannot be carried by any section: stiffen globally
        new = np.maximum(new, idx)
    return new, None, util_limit


def _stability_check(s: _IterativeSizing, idx, k: int, a_only: bool, few, v0):
    """Round ``k`` of the stability loop: the design check of the sections ``idx`` (buckling only with ``a_only``,
    for the combinations ``few`` if given; start vectors ``v0``), growing the cables for its forces, the history
    entry. Returns (analysis, ok: which of alpha_cr, utilization and displacement hold)."""
    d = s.check(idx, stability=True, v0=v0, forces=not a_only, buckling_for=few)
    a_min = d["buckling_alpha_cr"]
    ok = {"alpha": bool(a_min >= s.opts.min_alpha_cr),
          "util": bool(d["utilization"].max() <= s.opts.max_utilization + 1e-12),
          "disp": bool(d["max_displacement"] <= d["displacement_limit"])}
    if not a_only and s.resize_cables(d):
        ok["util"] = False  # the cables grew: analyse again
    s.history.append({"phase": "stability", "mass_kg": s.mass(idx), "alpha_cr": a_min,
                      "max_utilization": float(d["utilization"].max()) if not a_only else None,
                      "max_displacement": d["max_displacement"] if not a_only else None})
    s.report(f"stability round {k + 1}", alpha_cr=a_min)
    return d, ok


def _stability_rounds(s: _IterativeSizing, idx, util_limit: float):
    """The stability loop (:func:`size_iterative`): buckling-only rounds while alpha_cr < min_alpha_cr (with
    one bisection of an overshooting growth, :func:`_partial_growth`), then full rounds with the second-order
    forces. Returns (idx, final analysis, alpha_ok, stability rounds)."""
    min_alpha_cr, n_rounds = s.opts.min_alpha_cr, s.opts.stability_iterations
    v0 = prev = a_vec = None
    partial_done = False
    stab_rounds = 0
    for k in range(n_rounds + 1):
        a_only = k < n_rounds and s.history and s.history[-1].get("alpha_cr", np.inf) < min_alpha_cr
        # buckling-only rounds analyse the combinations whose alpha_cr was within 25 % of the lowest
        # (the full round after them analyses every one)
        few = np.isfinite(a_vec) & (a_vec <= 1.25 * np.nanmin(a_vec)) if a_only and a_vec is not None else None
        d, ok = _stability_check(s, idx, k, a_only, few, v0)
        if few is None:
            a_vec = np.where(d["uls"], d["alpha_cr"][:, 0], np.nan)
        v0 = {**(v0 or {}), **d["modes_full"]}
        if (a_only and ok["alpha"] and prev is not None and d["buckling_alpha_cr"] > 1.1 * min_alpha_cr
                and not partial_done):
            partial_done = True
            # the last growth overshot: take only its most effective part (bisection on the count)
            idx, d = _partial_growth(prev, idx, s.cat, s.L, min_alpha_cr, lambda j, few=few, v0=v0: s.check(
                j, stability=True, v0=v0, forces=False, buckling_for=few), s.history)
            prev = None
        if a_only and ok["alpha"]:
            continue  # alpha reached: the next round computes the second-order forces
        if all(ok.values()) or k == n_rounds:
            return idx, d, ok["alpha"], stab_rounds
        stab_rounds += 1
        new, prev, util_limit = _stability_growth(s, idx, d, ok, util_limit)
        if np.array_equal(new, idx):
            return idx, d, ok["alpha"], stab_rounds
        idx = new
    raise AssertionError("unreachable: the last stability round returns")


def _trim_rounds(s: _IterativeSizing, idx, r):
    """Up to ``trim_rounds`` rounds of lighter sections (:func:`_trim`), each kept only if every check
    still holds. Returns (idx, analysis, accepted rounds)."""
    opts = s.opts
    trimmed = 0
    for _ in range(opts.trim_rounds):
        new = _trim(idx, r, s.cat, opts.min_alpha_cr, opts.max_utilization, s.uls_table(r))
        if np.array_equal(new, idx):
            break
        d = s.check(new, stability=True, v0=r["modes_full"])
        feasible = (d["buckling_alpha_cr"] >= opts.min_alpha_cr
                    and d["utilization"].max() <= opts.max_utilization + 1e-12
                    and d["max_displacement"] <= d["displacement_limit"])
        s.history.append({"phase": "trim", "mass_kg": s.mass(new), "alpha_cr": d["buckling_alpha_cr"],
                          "max_utilization": float(d["utilization"].max()), "max_displacement": d["max_displacement"],
                          "accepted": bool(feasible)})
        s.report("trim round", alpha_cr=d["buckling_alpha_cr"], accepted=bool(feasible))
        if not feasible:
            break
        idx, r = new, d
        trimmed += 1
    return idx, r, trimmed


def _stability_design(s: _IterativeSizing, idx, util_limit: float):
    """The stability loop and the trim rounds. Returns (idx, final analysis, alpha_ok, stability rounds,
    extra Sizing fields)."""
    max_utilization = s.opts.max_utilization
    idx, r, alpha_ok, stab_rounds = _stability_rounds(s, idx, util_limit)
    trimmed = 0
    if (alpha_ok and r["utilization"].max() <= max_utilization + 1e-12
            and r["max_displacement"] <= r["displacement_limit"]):
        idx, r, trimmed = _trim_rounds(s, idx, r)
    extra = {"alpha_cr_min": float(r["buckling_alpha_cr"]), "combination_names": r["combination_names"],
             "trim_rounds": trimmed, "alpha_cr": [float(x) for x in r["alpha_cr"][:, 0]],
             "governing_combination": r["governing_combination"],
             "utilization_first_order": r["utilization_first_order"]}
    return idx, r, alpha_ok, stab_rounds, extra


def size_iterative(structure: dict, opts: MemberSizingOptions = MemberSizingOptions(), *, solver="auto",
                   progress=None, design="combinations") -> dict:
    """Iterative sizing (module docstring), settings ``opts`` (:class:`MemberSizingOptions`): strength loop,
    then the displacement loop, then (with ``opts.stability``) the stability loop.

    ``design``: ``"combinations"`` (default) checks the EN 1990 combinations of :mod:`nodes.loads`
    (or ``combinations``; ``load_cases`` are further basic cases); ``"load_cases"`` checks each of
    ``load_cases`` (format of :func:`nodes.fem.structure_load_cases`, unfactored), first-order only.
    ``solver``: the sparse factorization of :func:`nodes.fem.factor_free`; ``progress(message, **values)``
    is called after every round.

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
    if design not in ("combinations", "load_cases"):
        raise ValueError(f"design must be 'combinations' or 'load_cases', got {design!r}")
    s = _IterativeSizing(structure, opts, solver, progress, design)
    idx, _ = choose_sections(utilization_table(s.N0, np.zeros(len(s.L)), s.L_cr, s.cat, **s.kw), opts.max_utilization)
    idx, r, U, rounds, stable = _strength_rounds(s, idx)
    idx, r, util_limit, disp_rounds, repair_rounds = _displacement_rounds(s, idx, r, U)
    mass_first = s.mass(idx) + (s.cable_fields()["cable_mass_kg"] if len(s.cables) else 0.0)
    stab_rounds, alpha_ok, extra = 0, True, {}
    if design == "combinations" and opts.stability:
        idx, r, alpha_ok, stab_rounds, extra = _stability_design(s, idx, util_limit)
    counts = {"iterations": rounds, "displacement_rounds": disp_rounds, "repair_rounds": repair_rounds,
              "stability_rounds": stab_rounds, "strength_stable": stable}
    return _iterative_record(s, idx, r, alpha_ok, extra, counts, mass_first)


def _iterative_record(s: _IterativeSizing, idx, r, alpha_ok: bool, extra: dict, counts: dict,
                      mass_first: float) -> dict:
    """The Sizing record of the final sections ``idx`` with their final analysis ``r``: the loops' round
    ``counts``, convergence, cable fields and the standard load case's axial energy fraction."""
    max_utilization = s.opts.max_utilization
    util = r["utilization"]
    converged = bool(util.max() <= max_utilization + 1e-12 and r["max_displacement"] <= r["displacement_limit"]
                     and alpha_ok)
    if len(s.cables) and r.get("cable_utilization") is not None:
        extra["cable_utilization"] = r["cable_utilization"]
        extra["cable_slack_fraction"] = [float(1 - a.mean()) for a in r["cable_active"]]
        converged = converged and bool(np.max(r["cable_utilization"]) <= max_utilization + 1e-9)
    std = frame_check(s.structure, s.rec_of(idx, util), **dict(s.fem_kw, load_cases=None))
    extra.update({
        "mode": "iterative", **counts, "converged": converged, "max_displacement": float(r["max_displacement"]),
        "displacement_limit": float(r["displacement_limit"]), "mass_first_order_kg": mass_first,
        "axial_energy_fraction": float(std["axial_energy_fraction"]), "history": s.history,
        "n_insufficient": int((util > max_utilization + 1e-12).sum()), "design": s.design})
    rec = s.rec_of(idx, util)
    rec.update(extra)
    if len(s.cables):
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
    options = MemberSizingOptions

    def run(self, ctx, structure, opts):
        if "axial_force" not in structure:
            raise NodeError("the structure has no axial_force", input="structure")
        rec = _run_sizing(structure, opts, ctx.progress)
        return {"sizing": rec}, _sizing_metrics(ctx, structure, opts, rec)


def _run_sizing(structure: dict, opts: MemberSizingOptions, progress) -> dict:
    """The Sizing record of :func:`size_members` or :func:`size_iterative` (``opts.mode``); analysis and
    catalogue errors become NodeErrors naming the input or parameter."""
    try:
        if opts.mode == "axial":
            return size_members(structure, opts)
        return size_iterative(structure, opts, progress=progress)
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


def _sizing_metrics(ctx, structure: dict, opts: MemberSizingOptions, rec: dict) -> dict:
    """MemberSizing's metrics; warns when the iterative sizing did not converge."""
    mode, min_alpha_cr = opts.mode, opts.min_alpha_cr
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
                     + (f", alpha_cr {rec['alpha_cr_min']:.3g} (min {min_alpha_cr:g})"
                        if "alpha_cr_min" in rec else ""))
    return metrics
