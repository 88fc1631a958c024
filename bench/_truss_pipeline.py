"""The 2D pipeline truss of bench/michell2d.py (issue 5): the whole graph on one load case.

`truss_pipeline(name, P, f)` returns a dict with at least: faces, members, net (Σ|f|ℓ of the LP on the
quad net alone, None if HiGHS finds it infeasible), with_diagonals (the headline truss value, N*m),
diagonals_used, time_s; and "columns": {label: value} that michell2d.py prints as extra columns.

The headline ("with_diagonals") is, by a rule fixed before the results were seen, the final output of
the pipeline graph: TrussLP with the cell diagonals offered AND the geometry optimized (the paper's
step 4, docs/truss2d.md). The columns show the steps on the way: the forces Planarize left (the only
equilibrium of the quad net: it is a mechanism balanced in one geometry), the LP with the cell
diagonals at Planarize's geometry, and the geometry-optimized truss.
"""
from __future__ import annotations

import time

import numpy as np


def truss_pipeline(name, P, f, target_vertices=3000, cells_across=20):
    """Run the whole 2D graph on one case; Σ|f|ℓ of the LP on the quad net alone, with cell diagonals at
    Planarize's geometry, and after the geometry optimization (the headline)."""
    import tempfile

    import nodegraph

    span = float(np.ptp(P, axis=0).max())
    g = {"format": "nodegraph", "format_version": 1, "name": f"michell_{name}", "nodes": {
        "boundary": {"type": "BoundaryInput", "params": {"polygon": P.tolist(), "forces": f.tolist(),
                                                          "target_vertices": target_vertices}},
        "strip": {"type": "AiryStrip", "inputs": {"boundary": {"from": "boundary.boundary"}}},
        "opt": {"type": "FormStressOptimize", "params": {"mode": "plane", "solver": "convex"},
                "inputs": {"mesh": {"from": "boundary.mesh"}, "boundary": {"from": "boundary.boundary"},
                           "strip": {"from": "strip.strip"}}},
        "cross": {"type": "CrossField", "inputs": {"field": {"from": "opt.field"}}},
        "quads": {"type": "QuadExtract", "params": {"edge_length": span / cells_across},
                  "inputs": {"cross": {"from": "cross.cross"}, "boundary": {"from": "boundary.boundary"}}},
        "planar": {"type": "Planarize",
                   "inputs": {"mesh": {"from": "quads.mesh"}, "boundary": {"from": "boundary.boundary"}}},
        "lp_diag": {"type": "TrussLP", "params": {"add_cell_diagonals": True, "optimize_geometry": True,
                                                  "extra_members_radius": 2.5},
                    "inputs": {"structure": {"from": "planar.structure"}, "boundary": {"from": "boundary.boundary"}}},
    }, "outputs": {"truss": "lp_diag.structure"}}
    with tempfile.TemporaryDirectory() as cache:
        t0 = time.perf_counter()
        r = nodegraph.run(g, cache_dir=cache)
        t = time.perf_counter() - t0
        m = r.report["nodes"]["lp_diag"]["metrics"]
        s = r.node_outputs["planar"]["structure"]
        from nodes.truss2d import mechanism_report, min_volume_forces

        try:
            net = min_volume_forces(s["V"], s["edges"], s["vertex_load"])[1]
        except ValueError:
            net = None
        q = r.node_outputs["quads"]["mesh"]
        mech_in = mechanism_report(q["V"], s["edges"], s["vertex_load"])  # QuadExtract's geometry
        mech = mechanism_report(s["V"], s["edges"], s["vertex_load"])     # Planarize's geometry
    out = {"faces": len(s["face_offsets"]) - 1, "members": len(s["edges"]), "net": net,
           "with_diagonals": m["sum_abs_f_l_n_m"], "diagonals_used": m["n_diagonals_used"], "time_s": t,
           "columns": {
               "net: mechanisms / self-stresses": f"{mech['n_mechanisms']} / {mech['n_self_stress']}",
               "load work on mechanisms, QuadExtract -> Planarize":
                   f"{mech_in['load_work']:.1e} -> {mech['load_work']:.1e}",
               "Planarize forces (net)": round(m["sum_abs_f_l_before_n_m"], 4),
               "net+diag LP, Planarize geometry": round(m["sum_abs_f_l_fixed_geometry_n_m"], 4),
               "net+diag, geometry optimized (headline)": round(m["sum_abs_f_l_n_m"], 4),
               "geometry steps (LPs)": f"{m.get('geometry_steps', 0)} ({m.get('geometry_lp_solves', 0)})",
               "mean / max move (× mean member)": f"{m['mean_movement_rel']:.2f} / {m['max_movement_rel']:.2f}",
               "residual / load": f"{m['equilibrium_residual_rel_max']:.1e}",
           }}
    print(f"  {name}: truss pipeline {out} ({t:.1f} s)", flush=True)
    return out


def random_truss_cases(seeds, layout_nodes=800, cells_across=20, cache_dir=None):
    """The graph of graphs/truss2d_bridge.json (BoundaryInput -> AiryStrip -> FormStressOptimize (guided
    projection) -> CrossField -> QuadExtract (span / ``cells_across``) -> Planarize -> TrussLP with cell
    diagonals and geometry optimization) on the seeded random polygons of tests/random_polygons.py, each
    checked: exit without error, every member in the closed domain (``max_outside_distance``), equilibrium
    residual / largest load (independent sum, nodes.planarize_check), gap to the layout optimum on a grid
    of about ``layout_nodes`` nodes. ``cache_dir``: a node cache to reuse (default: a fresh one per case).
    Returns one dict per seed."""
    import json
    import os
    import sys
    import tempfile

    import shapely

    import nodegraph
    from nodes.oracle.layout import layout_optimize
    from nodes.planarize_check import equilibrium_residuals
    from nodes.truss2d import max_outside_distance

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
    from random_polygons import random_truss_case

    here = os.path.dirname(__file__)
    rows = []
    for seed in seeds:
        P, f, info = random_truss_case(seed)
        g = json.load(open(os.path.join(here, "..", "graphs", "truss2d_bridge.json")))
        g["nodes"].pop("usd", None)
        g.pop("summary", None)
        g["outputs"] = {"truss": "truss.structure"}
        g["nodes"]["boundary"]["params"].update(polygon=P.tolist(), forces=f.tolist())
        g["nodes"]["quads"]["params"]["edge_length"] = float(np.ptp(P, axis=0).max()) / cells_across
        row = {"seed": seed, "n": len(P), "convex": info["convex"]}
        t0 = time.perf_counter()
        try:
            with tempfile.TemporaryDirectory() as cache:
                r = nodegraph.run(g, cache_dir=cache_dir or cache)
            s = r.node_outputs["truss"]["structure"]
            m = r.report["nodes"]["truss"]["metrics"]
            R = equilibrium_residuals(s["V"], s["edges"], s["axial_force"], s["vertex_load"])
            row.update(ok=True, sum_fl=m["sum_abs_f_l_n_m"], converged=m.get("geometry_converged"),
                       stopped=m.get("geometry_stopped"), steps=m.get("geometry_steps"),
                       outside_m=max_outside_distance(s["V"], s["edges"], P),
                       eq_rel=float(np.abs(R).max() / np.abs(f).max()), warnings=r.report.get("warnings", []))
        except Exception as e:  # reported, the others go on
            row.update(ok=False, error=f"{type(e).__name__}: {e}"[:300])
        row["time_s"] = time.perf_counter() - t0
        if row["ok"]:
            lay = layout_optimize(P, f, float(np.sqrt(shapely.Polygon(P).area / layout_nodes)))
            row.update(layout=lay["volume"], gap=row["sum_fl"] / lay["volume"] - 1.0)
        print(f"  random {seed}: {row}", flush=True)
        rows.append(row)
    return rows
