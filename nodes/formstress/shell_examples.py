"""The shell example graphs (graphs/shell_*.json) run directly through the numeric functions, with the
independent checks used by the tests and benches: weak-form vertical equilibrium (nodes/formstress/check.py)
and alignment of principal stress and principal curvature directions."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from nodes.boundary import make_boundary, triangulate_domain

from .check import lumped_loads, weak_equilibrium
from .shell import SHELL_PARAMS, G, member_load, optimize_shell

__all__ = ["EXAMPLES", "GRAPHS_DIR", "field_loads", "load_example", "run_example"]

GRAPHS_DIR = Path(__file__).resolve().parents[2] / "graphs"
EXAMPLES = ("shell_square", "shell_rect_two_edges", "shell_freeform")


def load_example(name: str, target_vertices: int | None = None):
    """(boundary, mesh, shell_params) of graphs/<name>.json; ``target_vertices`` overrides the mesh size."""
    g = json.loads((GRAPHS_DIR / f"{name}.json").read_text())
    bp = dict(g["nodes"]["boundary"]["params"])
    op = {k: v for k, v in g["nodes"]["opt"]["params"].items() if k not in ("mode",)}
    b = make_boundary(bp["polygon"], z=bp.get("z", 0.0), support=bp.get("support", "fixed"))
    tv = target_vertices if target_vertices is not None else bp.get("target_vertices", 1000)
    m = triangulate_domain(b, edge_length=None if target_vertices is not None else bp.get("edge_length"),
                           target_vertices=tv)
    return b, m, op


def field_loads(field: dict, params: dict) -> np.ndarray:
    """Downward vertex loads (N) of a shell StressField, recomputed on the lifted triangles from the parameters."""
    p = {k: v.default for k, v in SHELL_PARAMS.items()}
    p.update(params)
    plan = p["area_load_n_per_m2"] if p["area_load_reference"] == "plan" else 0.0
    panel = (p["panel_load_n_per_m2"] if p.get("panel_density_kg_per_m3") is None
             else p["panel_density_kg_per_m3"] * p["panel_thickness_m"] * G)
    surf = panel + (p["area_load_n_per_m2"] if p["area_load_reference"] == "surface" else 0.0)
    if not p["include_member_weight"]:
        return lumped_loads(field["V"], field["F"], plan_load=plan, surface_load=surf)
    # members' weight per surface area: fully stressed mu |sigma_i|, at least the lightest members' (shell.member_load;
    # the smoothing eps of |sigma| is dropped: the check uses the exact absolute value)
    mu = G * p["steel_density_kg_per_m3"] / p["allowable_stress_pa"]
    w_min = p["min_member_weight_n_per_m"] / p["member_spacing_m"]
    mem, _, _ = member_load(field["sigma1"], field["sigma2"], mu, w_min, 1e-12)
    return lumped_loads(field["V"], field["F"], plan_load=plan, surface_load=surf, member_load=mem)


def run_example(name: str, target_vertices: int | None = None, **overrides):
    """Optimize an example; returns (field, metrics, history, weak-equilibrium check dict)."""
    b, m, params = load_example(name, target_vertices)
    params.update(overrides)
    field, metrics, hist = optimize_shell(m, b, **params)
    chk = weak_equilibrium(field["V"], field["F"], field["phi"], field_loads(field, params), field["boundary_vertex"],
                           b["polygon"])
    return field, metrics, hist, chk
