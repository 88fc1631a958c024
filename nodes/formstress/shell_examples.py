"""The shell example graphs (graphs/shell_*.json) run directly through the numeric functions, with the
independent checks used by the tests and benches: weak-form vertical equilibrium (nodes/formstress/check.py)
and alignment of principal stress and principal curvature directions."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from nodes.boundary import make_boundary, triangulate_domain

from .check import lumped_loads, weak_equilibrium
from .shell import G, ShellOptions, member_load, optimize_shell

__all__ = ["CASES", "EXAMPLES", "GRAPHS_DIR", "field_loads", "load_example", "run_case", "run_example"]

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
    p = ShellOptions(**params)
    plan = p.area_load_n_per_m2 if p.area_load_reference == "plan" else 0.0
    panel = (p.panel_load_n_per_m2 if p.panel_density_kg_per_m3 is None
             else p.panel_density_kg_per_m3 * p.panel_thickness_m * G)
    surf = panel + (p.area_load_n_per_m2 if p.area_load_reference == "surface" else 0.0)
    if not p.include_member_weight:
        return lumped_loads(field["V"], field["F"], plan_load=plan, surface_load=surf)
    # members' weight per surface area: fully stressed mu |sigma_i|, at least the lightest members' (shell.member_load;
    # the smoothing eps of |sigma| is dropped: the check uses the exact absolute value)
    mu = G * p.steel_density_kg_per_m3 / p.allowable_stress_pa
    w_min = p.min_member_weight_n_per_m / p.member_spacing_m
    mem, _, _ = member_load(field["sigma1"], field["sigma2"], mu, w_min, 1e-12)
    return lumped_loads(field["V"], field["F"], plan_load=plan, surface_load=surf, member_load=mem)


def run_example(name: str, target_vertices: int | None = None, **overrides):
    """Optimize an example; returns (field, metrics, history, weak-equilibrium check dict)."""
    b, m, params = load_example(name, target_vertices)
    params.update(overrides)
    field, metrics, hist = optimize_shell(m, b, ShellOptions(**params))
    chk = weak_equilibrium(field["V"], field["F"], field["phi"], field_loads(field, params), field["boundary_vertex"],
                           b["polygon"])
    return field, metrics, hist, chk


def _ellipse(a=15.0, b=9.0, n=24):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[a * np.cos(t), b * np.sin(t)].round(6).tolist()


#: boundaries that are not the examples (a trapezoid with one free edge, a pentagon mixing fixed, free_z and
#: unsupported edges, an ellipse and an L-shape on fixed edges, a square with two sloped edges), run with the demo
#: graph's shell parameters (surface loads 500 + 1000 N/m^2, member weight, alignment)
CASES = {
    "trapezoid": {"polygon": [[0, 0], [30, 0], [22, 16], [8, 16]], "z": 0.0,
                  "support": ["fixed", "fixed", "none", "fixed"]},
    "pentagon": {"polygon": [[0, 0], [24, 0], [30, 14], [12, 24], [-4, 13]], "z": [0, 0, 1, 2, 1],
                 "support": ["fixed", "free_z", "none", "fixed", "free_z"]},
    "ellipse": {"polygon": _ellipse(), "z": 0.0, "support": "fixed"},
    "sloped_square": {"polygon": [[0, 0], [20, 0], [20, 20], [0, 20]], "z": [0, 0, 3, 3], "support": "fixed"},
    "lshape": {"polygon": [[0, 0], [24, 0], [24, 10], [10, 10], [10, 24], [0, 24]], "z": 0.0, "support": "fixed"},
    "square": {"polygon": [[0, 0], [20, 0], [20, 20], [0, 20]], "z": 0.0, "support": "fixed"},
}
CASE_PARAMS = {"area_load_reference": "surface", "include_member_weight": True, "align_curvature": True}


def run_case(name: str, target_vertices: int = 1000, **overrides):
    """Optimize one of :data:`CASES`; returns (field, metrics, boundary, mesh)."""
    c = CASES[name]
    b = make_boundary(c["polygon"], z=c["z"], support=c["support"])
    m = triangulate_domain(b, target_vertices=target_vertices)
    params = dict(CASE_PARAMS)
    params.update(overrides)
    field, metrics, _ = optimize_shell(m, b, ShellOptions(**params))
    return field, metrics, b, m


def main(argv=None):
    """``python -m nodes.formstress.shell_examples [case,...] [target_vertices]``: one line per case (iterations,
    converged, worst family, target, support height error, time), then one line of JSON."""
    import sys
    import time

    argv = sys.argv[1:] if argv is None else argv
    names = argv[0].split(",") if argv else list(CASES)
    nv = int(argv[1]) if len(argv) > 1 else 1000
    rows = []
    for name in names:
        t = time.perf_counter()
        _, met, _, _ = run_case(name, nv)
        row = {"case": name, "vertices": met["vertices"], "iterations": met["iterations"],
               "converged": met["converged"], "worst_family": met["worst_family"],
               "max_rms": met["max_rms_residual"], "target_n_m": met["target_n_m"],
               "support_height_error_m": met["support_height_error_m"], "time_s": time.perf_counter() - t,
               "alignment_mean_deg": met["alignment_mean_deg"], "above_tol": met["above_tol"],
               "target_last_change_rel": met["target_last_change_rel"]}
        rows.append(row)
        print(f"{name:14s} {row['vertices']:5d} v {row['iterations']:4d} it {'conv' if row['converged'] else 'NOT '} "
              f"{row['worst_family']:>9s} {row['max_rms']:.1e}  target {row['target_n_m']:.3e} N*m  "
              f"z err {row['support_height_error_m']:.1e} m  align {row['alignment_mean_deg']:.2f} deg  "
              f"{row['time_s']:.1f} s  above tol {row['above_tol']} target change {row['target_last_change_rel']:.1e}",
              flush=True)
    print(json.dumps({"bench": "shell_cases", "rows": rows}))


if __name__ == "__main__":
    main()
