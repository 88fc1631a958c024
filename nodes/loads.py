"""Actions and their combinations (EN 1990 6.4.3.2 / 6.10 for ULS, 6.5.3 / 6.14b for SLS).

Basic load cases (characteristic values, unfactored), built from a Structure record:

* ``G``: permanent: the members' self-weight ``mass_per_m g`` (consistent member load, -z) plus the
  permanent area load (panels) on every face;
* ``Q``: variable area load (maintenance, snow) on every face;
* ``Q_x_low``, ``Q_x_high``, ``Q_y_low``, ``Q_y_high``: the variable area load on the faces whose
  centroid lies below / above the middle of the plan's bounding box in x (resp. y): the patterned
  arrangements that govern shallow shells (the variable action placed where it is unfavourable).

Area loads act on the face area, shared equally by the face's vertices (:func:`nodes.fem.vertex_area_loads`).
The split of the Structure's ``area_load_n_per_m2`` (panels + further area loads) into permanent and
variable parts: ``permanent_area_load`` (N/m^2) if given, else the Structure's ``panel_load_n_per_m2``
field if present (Planarize stores its ``panel_load_n_per_m2`` parameter there in shell mode), else none
(the whole area load variable, which is on the safe side for these combinations: 1.5 > 1.35 and the
patterns leave the unloaded half lighter). Without a variable area load (``q = 0``) the default
combinations are ``gamma_G G`` (ULS) and ``G`` (SLS) alone.

Default combinations (:func:`en1990_combinations`): ULS ``gamma_G G + gamma_Q Q`` with the variable load on
the full plan and on each half (5 combinations, 6.10 with one variable action, psi_0 not needed);
SLS characteristic ``G + Q`` (6.14b) for the displacement limit. A combination is a dict
``{"name", "type": "ULS" | "SLS", "factors": {case name: factor}}``; user load cases (the ``load_cases``
format of :func:`nodes.fem.structure_load_cases`) are further basic cases that combinations may name.
"""
from __future__ import annotations

import numpy as np

from .fem import G_ACC, LoadCaseError, structure_load_cases, vertex_area_loads

__all__ = [
    "PATTERN_CASES",
    "area_load_split",
    "basic_load_cases",
    "combine",
    "en1990_combinations",
    "load_combinations",
]

PATTERN_CASES = ("Q_x_low", "Q_x_high", "Q_y_low", "Q_y_high")


def area_load_split(structure: dict, permanent_area_load=None) -> tuple[float, float, str]:
    """``(g, q, source)``: permanent and variable area loads (N/m^2) and where the split came from."""
    total = float(structure.get("area_load_n_per_m2", 0.0))
    if permanent_area_load is not None:
        g, src = float(permanent_area_load), "parameter permanent_area_load_n_per_m2"
    elif structure.get("panel_load_n_per_m2") is not None:
        g, src = float(structure["panel_load_n_per_m2"]), "structure panel_load_n_per_m2"
    else:
        return 0.0, total, "structure has no panel/variable split: the whole area load taken as variable"
    if g < 0 or g > total + 1e-9:
        raise LoadCaseError(f"permanent area load {g} N/m^2 must lie in [0, area_load_n_per_m2 = {total}]")
    return g, total - g, src


def _face_centroids(V, fv, fo):
    sizes = np.diff(fo)
    face_of = np.repeat(np.arange(len(sizes)), sizes)
    c = np.zeros((len(sizes), 3))
    np.add.at(c, face_of, V[fv])
    return c / np.maximum(sizes, 1)[:, None]


def _faces_subset(fv, fo, keep):
    sizes = np.diff(fo)
    sel = np.repeat(keep, sizes)
    return fv[sel], np.concatenate([[0], np.cumsum(sizes[keep])])


def basic_load_cases(structure: dict, mass_per_m, *, permanent_area_load=None, patterns: bool = True,
                     user_cases=None, panel_load_source: str = "area_load") -> dict:
    """The basic (characteristic) load cases of the module docstring, plus ``user_cases``.

    Returns ``{"names", "P" (nb,nv,6) N, "q" (nb,m,3) N/m, "permanent_area_load", "variable_area_load",
    "split_source"}``. ``panel_load_source='vertex_load'`` takes the permanent nodal loads from the
    Structure's ``vertex_load`` instead of the area load (then no variable cases)."""
    V = np.asarray(structure["V"], dtype=np.float64)
    nv, m = V.shape[0], len(structure["edges"])
    fv = np.asarray(structure["face_vertices"], dtype=np.int64)
    fo = np.asarray(structure["face_offsets"], dtype=np.int64)
    mass_per_m = np.asarray(mass_per_m, dtype=np.float64)
    names, Ps, qs = [], [], []

    def add(name, fz=None, self_weight=0.0, P=None):
        Pc = np.zeros((nv, 6)) if P is None else np.asarray(P, dtype=np.float64).copy()
        if fz is not None:
            Pc[:, 2] += fz
        qc = np.zeros((m, 3))
        qc[:, 2] = -self_weight * mass_per_m * G_ACC
        names.append(name)
        Ps.append(Pc)
        qs.append(qc)

    if panel_load_source == "vertex_load":
        g, qv, src = 0.0, 0.0, "structure vertex_load taken as permanent"
        P = np.zeros((nv, 6))
        P[:, :3] = np.asarray(structure["vertex_load"], dtype=np.float64)
        add("G", None, 1.0, P)
    elif panel_load_source == "area_load":
        g, qv, src = area_load_split(structure, permanent_area_load)
        add("G", vertex_area_loads(V, fv, fo, g), 1.0)
        add("Q", vertex_area_loads(V, fv, fo, qv))
        if patterns and len(fo) > 1:
            c = _face_centroids(V, fv, fo)
            lo, hi = V[:, :2].min(axis=0), V[:, :2].max(axis=0)
            mid = 0.5 * (lo + hi)
            for ax, lab in ((0, "x"), (1, "y")):
                for side, keep in (("low", c[:, ax] < mid[ax]), ("high", c[:, ax] >= mid[ax])):
                    sfv, sfo = _faces_subset(fv, fo, keep)
                    add(f"Q_{lab}_{side}", vertex_area_loads(V, sfv, sfo, qv))
    else:
        raise LoadCaseError(f"panel_load_source must be 'area_load' or 'vertex_load', got {panel_load_source!r}")
    if user_cases:
        un, uP, uq = structure_load_cases(structure, mass_per_m, user_cases, panel_load_source)
        for j, n in enumerate(un):
            if n in names:
                raise LoadCaseError(f"load case name {n!r} is taken by a standard case ({names})")
            names.append(n)
            Ps.append(uP[j])
            qs.append(uq[j])
    return {"names": names, "P": np.array(Ps), "q": np.array(qs), "permanent_area_load": g,
            "variable_area_load": qv, "split_source": src}


def en1990_combinations(gamma_g: float = 1.35, gamma_q: float = 1.5, patterns: bool = True,
                        variable: bool = True) -> list[dict]:
    """EN 1990 combinations with one variable action: ULS ``gamma_G G + gamma_Q Q`` on the full plan
    (and each half if ``patterns``); SLS characteristic ``G + Q``."""
    if not variable:
        return [{"name": f"ULS {gamma_g:g}G", "type": "ULS", "factors": {"G": gamma_g}},
                {"name": "SLS G", "type": "SLS", "factors": {"G": 1.0}}]
    out = [{"name": f"ULS {gamma_g:g}G+{gamma_q:g}Q", "type": "ULS", "factors": {"G": gamma_g, "Q": gamma_q}}]
    if patterns:
        lab = {"Q_x_low": "x<mid", "Q_x_high": "x>mid", "Q_y_low": "y<mid", "Q_y_high": "y>mid"}
        for case in PATTERN_CASES:
            out.append({"name": f"ULS {gamma_g:g}G+{gamma_q:g}Q({lab[case]})", "type": "ULS",
                        "factors": {"G": gamma_g, case: gamma_q}})
    out.append({"name": "SLS G+Q", "type": "SLS", "factors": {"G": 1.0, "Q": 1.0}})
    return out


def combine(basic: dict, combinations: list[dict]) -> dict:
    """Factored loads of the combinations: ``{"names", "types", "P" (nc,nv,6), "q" (nc,m,3),
    "uls" (nc,) bool, "sls" (nc,) bool}``. Raises :class:`LoadCaseError` on a malformed combination."""
    idx = {n: j for j, n in enumerate(basic["names"])}
    P = np.zeros((len(combinations),) + basic["P"].shape[1:])
    q = np.zeros((len(combinations),) + basic["q"].shape[1:])
    names, types = [], []
    for c, comb in enumerate(combinations):
        if not isinstance(comb, dict) or not isinstance(comb.get("factors"), dict):
            raise LoadCaseError(f"combination {c} must be a dict with 'factors': {{case: factor}}, got {comb!r}")
        unknown = set(comb) - {"name", "type", "factors"}
        if unknown:
            raise LoadCaseError(f"combination {c}: unknown keys {sorted(unknown)}")
        typ = str(comb.get("type", "ULS")).upper()
        if typ not in ("ULS", "SLS"):
            raise LoadCaseError(f"combination {c}: type must be 'ULS' or 'SLS', got {comb.get('type')!r}")
        for case, f in comb["factors"].items():
            if case not in idx:
                raise LoadCaseError(f"combination {c}: unknown load case {case!r}; known: {basic['names']}")
            P[c] += float(f) * basic["P"][idx[case]]
            q[c] += float(f) * basic["q"][idx[case]]
        names.append(str(comb.get("name", f"{typ} {c}")))
        types.append(typ)
    if len(set(names)) != len(names):
        raise LoadCaseError(f"combination names must be unique: {names}")
    t = np.array(types)
    if not (t == "ULS").any():
        raise LoadCaseError("at least one ULS combination is needed")
    return {"names": names, "types": types, "P": P, "q": q, "uls": t == "ULS", "sls": t == "SLS"}


def load_combinations(structure: dict, mass_per_m, *, combinations=None, load_cases=None, gamma_g: float = 1.35,
                      gamma_q: float = 1.5, patterns: bool = True, permanent_area_load=None,
                      panel_load_source: str = "area_load") -> dict:
    """Basic cases and combinations in one call: the EN 1990 defaults (:func:`en1990_combinations`),
    or ``combinations`` if given; with ``load_cases`` but no ``combinations`` each user case alone
    (factor 1) as a ULS and an SLS combination (``"ULS <name>"``, ``"SLS <name>"``). Returns :func:`combine`'s
    dict plus ``basic`` (the basic cases)."""
    basic = basic_load_cases(structure, mass_per_m, permanent_area_load=permanent_area_load, patterns=patterns,
                             user_cases=load_cases, panel_load_source=panel_load_source)
    if combinations is None and load_cases:
        # user cases without combinations: each case on its own, unfactored, as a ULS and an SLS combination
        user = basic["names"][len(basic["names"]) - len(load_cases):]
        combinations = [{"name": f"{t} {n}", "type": t, "factors": {n: 1.0}} for t in ("ULS", "SLS") for n in user]
    elif combinations is None:
        combinations = en1990_combinations(gamma_g, gamma_q, patterns and "Q_x_low" in basic["names"],
                                           variable="Q" in basic["names"] and basic["variable_area_load"] > 0)
    out = combine(basic, combinations)
    out["basic"] = basic
    out["combinations"] = combinations
    return out
