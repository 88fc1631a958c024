"""Convex optimum of the continuum target vs. ground-structure layout optimization, 2D load cases.

Compared quantity (both sides, N*m): the Michell volume measure Σ|f|ℓ (= volume × allowable stress).
Continuum, two discretizations of ∫|σ1|+|σ2| dA + Σ members |jump|·length, each at its SOCP optimum
on the same meshes (target 1000, 3000, 7000 vertices):
  * local fit (nodes/formstress/plane.py + convex.py): nodal φ, Hessian per vertex from local
    polynomial fits; what FormStressOptimize solves by default and what fig14 compares against. Not a
    bound of the continuum optimum (optimistic on kinked potentials).
  * P2 (nodes/formstress/p2.py): continuous piecewise-quadratic φ, exact face Hessians, gradient jumps
    across every edge (trapezoid rule on 3 points: an upper bound). Every P2 φ is an admissible stress
    function, so the P2 value is an UPPER bound of the continuum optimum, like the layout value.
Layout: minimum Σ ℓ|q| over all node pairs of a grid (HiGHS) at decreasing grid spacing (an upper
bound of the continuum optimum at every spacing).
  * P2 on crease-conforming meshes (BoundaryInput creases="corner_diagonals"): the same P2 problem on
    meshes that contain every straight segment between two polygon vertices inside the domain as a
    chain of edges, so that a bar between two loaded points or corners is representable exactly (a
    bar off the mesh lines is smeared over a band of triangles and converges like h^0.7).
Headline gap: P2 on the crease-conforming mesh at the 7000 target (must have <= 10k vertices),
|P2 - layout(finest grid)| / layout(finest grid). The gaps of P2 on the plain mesh and of the local fit
are reported beside it.
Run from the repository root: .venv/bin/python bench/michell2d.py [--quick] [--no-truss]
     .venv/bin/python bench/michell2d.py --random N   (the pipeline truss on N seeded random
     polygons, tests/random_polygons.py: ok fraction, gap to the layout optimum, members outside)
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _cases import michell_cases
from _truss_pipeline import random_truss_cases, truss_pipeline

from nodes.airy import airy_strip
from nodes.boundary import make_boundary, signed_area, triangulate_domain
from nodes.formstress.convex import solve_plane_convex
from nodes.formstress.p2 import solve_plane_p2
from nodes.formstress.plane import build_plane_problem
from nodes.oracle.layout import layout_optimize

MESHES = (1000, 3000, 7000)
GRID_NODES = (300, 1000, 2000)


def _p2_row(label, m, s):
    """Solve the P2 problem on mesh m; print and return (vertices, P2 nodes, target N*m, time s)."""
    t0 = time.perf_counter()
    r = solve_plane_p2(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s)
    dt = time.perf_counter() - t0
    print(f"  {label} {r['n_vertices']} vertices ({r['n_nodes']} nodes) -> {r['target_n_m']:.5f} "
          f"(area {r['area_term']:.4f}, creases {r['interior_jump_term']:.4f}, boundary "
          f"{r['boundary_term']:.4f}; {dt:.1f} s)", flush=True)
    return r["n_vertices"], r["n_nodes"], r["target_n_m"], dt


def main(quick=False, truss=True):
    meshes = MESHES[:2] if quick else MESHES
    grids = GRID_NODES[:2] if quick else GRID_NODES
    results = []
    for name, (P, f, known) in michell_cases().items():
        P = np.asarray(P, float)
        f = np.asarray(f, float)
        b = make_boundary(P.tolist(), forces=f.tolist())
        s = airy_strip(b["polygon"], b["forces"])
        conv, p2, p2c = [], [], []
        for nv in meshes:
            creased = triangulate_domain(b, target_vertices=nv, creases="corner_diagonals")
            p2c.append(_p2_row(f"{name}: P2 creased", creased, s))
            m = triangulate_domain(b, target_vertices=nv)
            pb = build_plane_problem(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s)
            t0 = time.perf_counter()
            _, info = solve_plane_convex(pb)
            conv.append((int(pb.n), info["target"] * pb.Fs * pb.L, time.perf_counter() - t0))
            print(f"  {name}: local fit {pb.n} vertices -> {conv[-1][1]:.5f} ({conv[-1][2]:.1f} s)", flush=True)
            p2.append(_p2_row(f"{name}: P2", m, s))
        lay = []
        area = signed_area(b["polygon"])
        for nn in grids:
            h = float(np.sqrt(area / nn))
            r = layout_optimize(b["polygon"], b["forces"], h)
            lay.append((h, r["n_nodes"], r["volume"], r["time_s"], r["converged"]))
            print(f"  {name}: layout h={h:.4f} ({r['n_nodes']} nodes) -> {r['volume']:.5f} ({r['time_s']:.1f} s, "
                  f"{r['method']}, converged {r['converged']})", flush=True)
        if p2c[-1][0] > 10000:
            raise SystemExit(f"{name}: the crease-conforming mesh has {p2c[-1][0]} > 10000 vertices")
        gap = abs(p2c[-1][2] - lay[-1][2]) / lay[-1][2]
        gap_plain = abs(p2[-1][2] - lay[-1][2]) / lay[-1][2]
        gap_fit = abs(conv[-1][1] - lay[-1][2]) / lay[-1][2]
        if truss:
            try:
                tr = truss_pipeline(name, P, f)
            except Exception as e:  # a failing case is reported in the table, the others go on
                print(f"  {name}: truss pipeline FAILED: {type(e).__name__}: {e}", flush=True)
                tr = {"faces": 0, "members": 0, "net": None, "with_diagonals": float("nan"), "diagonals_used": 0,
                      "error": f"{type(e).__name__}: {e}"}
        else:
            tr = {"faces": 0, "members": 0, "net": None, "with_diagonals": float("nan"), "diagonals_used": 0}
        results.append({"case": name, "convex": conv, "p2": p2, "p2c": p2c, "layout": lay, "gap": gap,
                        "gap_plain": gap_plain, "gap_fit": gap_fit,
                        "known": known, "truss": tr, "truss_gap": tr["with_diagonals"] / lay[-1][2] - 1.0,
                        "net_gap": (tr["net"] / lay[-1][2] - 1.0) if tr["net"] is not None else None})
    print()
    print("| case | known | local fit (vertices: value) | P2 plain (vertices / P2 nodes: value) "
          "| P2 creased (vertices / P2 nodes: value) | layout (grid h: nodes: value) "
          "| gap P2 creased | gap P2 plain | gap local fit |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in results:
        cs = ", ".join(f"{n}: {v:.4f}" for n, v, _ in r["convex"])
        ps = ", ".join(f"{n} / {nn}: {v:.4f}" for n, nn, v, _ in r["p2"])
        pc = ", ".join(f"{n} / {nn}: {v:.4f}" for n, nn, v, _ in r["p2c"])
        ls = ", ".join(f"{h:.3f}: {nn}: {v:.4f}" for h, nn, v, _, _ in r["layout"])
        kn = f"{r['known']:.4f}" if r["known"] is not None else "-"
        print(f"| {r['case']} | {kn} | {cs} | {ps} | {pc} | {ls} | {100 * r['gap']:.2f} % | "
              f"{100 * r['gap_plain']:.2f} % | {100 * r['gap_fit']:.2f} % |")
    print(f"(Σ|f|ℓ in N*m for unit loads; load average {os.getloadavg()[0]:.2f})")
    print("P2 solve times plain / creased (s): " + "; ".join(
        r["case"] + " " + ", ".join(f"{t:.0f}" for *_, t in r["p2"]) + " / "
        + ", ".join(f"{t:.0f}" for *_, t in r["p2c"]) for r in results))
    print()
    if not truss:
        print("(truss pipeline not run: --no-truss)")
        print(json.dumps({"bench": "michell2d", "max_gap_convex_vs_layout": round(max(r["gap"] for r in results), 5),
                          "convex_discretization": "p2_creased",
                          "max_gap_p2_plain_vs_layout": round(max(r["gap_plain"] for r in results), 5),
                          "max_gap_local_fit_vs_layout": round(max(r["gap_fit"] for r in results), 5),
                          "max_gap_truss_vs_layout": None}))
        return
    print("The truss at the end of the 2D pipeline (BoundaryInput -> AiryStrip -> FormStressOptimize -> CrossField ->")
    print("QuadExtract -> Planarize (truss2d) -> TrussLP), Σ|f|ℓ beside the layout optimum at the finest grid:")
    extra = list(dict.fromkeys(k for r in results for k in r["truss"].get("columns", {})))
    print("| case | quads (members) | quad net alone | net + cell diagonals (used) | layout | gap net | gap net+diag |"
          + "".join(f" {k} |" for k in extra))
    print("|---|---|---|---|---|---|---|" + "---|" * len(extra))
    for r in results:
        t = r["truss"]
        net = f"{t['net']:.4f}" if t["net"] is not None else "infeasible"
        gn = f"{100 * r['net_gap']:.1f} %" if r["net_gap"] is not None else "-"
        cols = t.get("columns", {})
        print(f"| {r['case']} | {t['faces']} ({t['members']}) | {net} | "
              f"{t['with_diagonals']:.4f} ({t['diagonals_used']}) | "
              f"{r['layout'][-1][2]:.4f} | {gn} | {100 * r['truss_gap']:.1f} % |"
              + "".join(f" {cols.get(k, '-')} |" for k in extra))
    print(json.dumps({"bench": "michell2d", "max_gap_convex_vs_layout": round(max(r["gap"] for r in results), 5),
                      "convex_discretization": "p2_creased",
                          "max_gap_p2_plain_vs_layout": round(max(r["gap_plain"] for r in results), 5),
                      "max_gap_local_fit_vs_layout": round(max(r["gap_fit"] for r in results), 5),
                      "max_gap_truss_vs_layout": (round(max(r["truss_gap"] for r in results), 5)
                                                  if all(np.isfinite(r["truss_gap"]) for r in results) else None)}))


def main_random(n):
    """The pipeline truss on the first n seeded random polygons; prints a table and one line of JSON."""
    rows = random_truss_cases(range(n))
    print("| seed | vertices | convex | ok | Σ|f|ℓ (N·m) | layout | gap | stopped (steps) | outside (m) | "
          "residual / max load | time (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if r["ok"]:
            print(f"| {r['seed']} | {r['n']} | {r['convex']} | yes | {r['sum_fl']:.6g} | {r['layout']:.6g} | "
                  f"{100 * r['gap']:.2f} % | {r['stopped']} ({r['steps']}) | {r['outside_m']:.1e} | "
                  f"{r['eq_rel']:.1e} | "
                  f"{r['time_s']:.0f} |")
        else:
            print(f"| {r['seed']} | {r['n']} | {r['convex']} | no: {r['error']} | | | | | | | {r['time_s']:.0f} |")
    ok = [r for r in rows if r["ok"] and r["outside_m"] <= 1e-9 and r["eq_rel"] <= 1e-8]
    gaps = [r["gap"] for r in rows if r["ok"]]
    print(json.dumps({"bench": "michell2d_random", "cases": len(rows), "truss_ok_fraction": len(ok) / max(len(rows), 1),
                      "truss_gap_median": float(np.median(gaps)) if gaps else None,
                      "truss_gap_max": float(np.max(gaps)) if gaps else None,
                      "max_outside_m": float(max((r["outside_m"] for r in rows if r["ok"]), default=0.0)),
                      "converged_fraction": (float(np.mean([bool(r["converged"]) for r in rows if r["ok"]]))
                                             if gaps else None),
                      "crashes": sum(not r["ok"] for r in rows)}))


if __name__ == "__main__":
    if "--random" in sys.argv:
        main_random(int(sys.argv[sys.argv.index("--random") + 1]))
    else:
        main(quick="--quick" in sys.argv, truss="--no-truss" not in sys.argv)
