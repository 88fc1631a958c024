"""Paper Fig. 14: 10 rounds of guided projection on four random 2D problems (~1600 vertices each),
against the true optimum of the same discretization (convex SOCP, Clarabel).

Paper: 0.14-0.18 s (Intel i5-6500), target 10-12 % above IPOPT. Goal here: < 0.2 s, within 5 %.
Run from the repository root: .venv/bin/python bench/fig14.py
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _cases import random_case

from nodes.airy import airy_strip
from nodes.boundary import make_boundary, triangulate_domain
from nodes.formstress.convex import solve_plane_convex
from nodes.formstress.plane import build_plane_problem, solve_plane_gp

ROUNDS = 10
REPEATS = 3


def main():
    rows = []
    for seed in range(4):
        P, f = random_case(seed, n_poly=8)
        b = make_boundary(P.tolist(), forces=f.tolist())
        m = triangulate_domain(b, target_vertices=1600)
        s = airy_strip(b["polygon"], b["forces"])
        t0 = time.perf_counter()
        pb = build_plane_problem(m["V"], m["F"], m["boundary_vertex"], m["vertex_edge"], s)
        t_ops = time.perf_counter() - t0
        uc, cinfo = solve_plane_convex(pb)
        times, setups, cpus = [], [], []
        for _ in range(REPEATS):
            u, res, info = solve_plane_gp(pb, iterations=ROUNDS)
            times.append(res.time_s)
            cpus.append(res.cpu_s)
            setups.append(info["setup_s"])
        ratio = pb.target(u) / cinfo["target"]
        scale = pb.Fs * pb.L
        rows.append({"mesh": seed, "vertices": int(pb.n), "unknowns": len(pb.interior),
                     "gp_time_s": min(times), "gp_time_median_s": float(np.median(times)), "gp_cpu_s": min(cpus),
                     "gp_setup_s": min(setups), "operators_s": t_ops,
                     "gp_target": pb.target(u) * scale, "convex_target": cinfo["target"] * scale,
                     "ratio": ratio, "convex_time_s": cinfo["time_s"], "backend": res.backend,
                     "ratio_per_round": [t / cinfo["target"] for t in info["targets"]]})
    print(f"Fig. 14 experiment: {ROUNDS} rounds of guided projection (nuclear IRLS, backend {rows[0]['backend']}), "
          f"time = best of {REPEATS} (median in brackets); load average {os.getloadavg()[0]:.2f}")
    print(f"{'mesh':>4} {'verts':>6} {'unknowns':>8} {'GP time s':>16} {'CPU s':>6} {'setup s':>8} {'ops s':>6} "
          f"{'GP target':>10} {'convex':>10} {'ratio':>6} {'convex s':>8}")
    for r in rows:
        print(f"{r['mesh']:>4} {r['vertices']:>6} {r['unknowns']:>8} {r['gp_time_s']:>8.3f} "
              f"({r['gp_time_median_s']:.3f}) "
              f"{r['gp_cpu_s']:>6.3f} "
              f"{r['gp_setup_s']:>8.3f} {r['operators_s']:>6.3f} {r['gp_target']:>10.4f} {r['convex_target']:>10.4f} "
              f"{r['ratio']:>6.3f} {r['convex_time_s']:>8.2f}")
    print("ratio to the convex optimum after each round (mesh 0):",
          " ".join(f"{x:.3f}" for x in rows[0]["ratio_per_round"]))
    print("(time: wall clock of the 10 rounds; CPU s: their process CPU time, best of the repeats: the figure an idle\n"
          " machine would show, since the small systems are factorized with one BLAS thread)")
    print(json.dumps({"bench": "fig14", "max_time_s": round(max(r["gp_time_s"] for r in rows), 4),
                      "max_cpu_s": round(max(r["gp_cpu_s"] for r in rows), 4),
                      "max_ratio_to_convex": round(max(r["ratio"] for r in rows), 4)}))


if __name__ == "__main__":
    main()
