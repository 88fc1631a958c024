"""Benchmark of CrossField + QuadExtract on a 10k-vertex input mesh (issue 5).

Run from the repository root: ``.venv/bin/python bench/quad.py``. Prints one table row per
case, then one JSON line with the figures of the main case (an L-shaped shell, saddle-shaped design
surface, Hessian field with a star isotropic point, edge length 0.1 m = about 40 quads across).
"""
from __future__ import annotations

import json
import os
import time

from nodegraph.testing import run_node
from nodes.quad.node import CrossField, QuadExtract
from nodes.quad.synthetic import L_SHAPE, SQUARE, make_case

CASES = [
    # name, field, height, polygon, designed, edge_length; the L's star sits at (-1, -1)
    ("L star saddle (main)", "star", "saddle", L_SHAPE, None, 0.1),
    ("square lemon flat", "lemon", "flat", SQUARE, None, 0.1),
    ("L designed +-1/4 flat", "designed", "flat", L_SHAPE, ([(-1.0, -1.0), (-1.0, 1.0)], [1, -1]), 0.1),
    ("square curvature dome", "curvature", "dome", SQUARE, None, 0.1),
]


def run_case(field, height, polygon, designed, ell, nv=10_000):
    center = (-1.0, -1.0) if polygon is L_SHAPE else (0.0, 0.0)
    rec, boundary, _ = make_case(field, height, polygon=polygon, target_vertices=nv, designed=designed,
                                    center=center)
    t0 = time.perf_counter()
    out, m1 = run_node(CrossField, inputs={"field": rec}, params={"smoothing": 0.05})
    t1 = time.perf_counter()
    _, m2 = run_node(QuadExtract, inputs={"cross": out["cross"], "boundary": boundary}, params={"edge_length": ell})
    t2 = time.perf_counter()
    return len(rec["V"]), t1 - t0, t2 - t1, m1, m2


def main():
    only_main = os.environ.get("QUAD_BENCH_MAIN_ONLY") == "1"
    rows = []
    print(f"load: {os.getloadavg()[0]:.2f} (1-min average, 2 cores)")
    hdr = (f"{'case':26s} {'nv':>6s} {'field s':>8s} {'quad s':>7s} {'total':>6s} {'sing':>4s} {'int.quad':>8s} "
           f"{'flips':>5s} {'corner°':>8s} {'misal°':>7s} {'L/target':>8s} {'plan.mean':>9s} {'plan.max':>8s} "
           f"{'irreg*':>6s}")
    print(hdr)
    for i, (name, field, height, poly, des, ell) in enumerate(CASES):
        if only_main and i:
            break
        nv, tf, tq, m1, m2 = run_case(field, height, poly, des, ell)
        rows.append((name, nv, tf, tq, m1, m2))
        print(f"{name:26s} {nv:6d} {tf:8.2f} {tq:7.2f} {tf + tq:6.2f} {m1['n_singularities']:4d} "
              f"{m2['interior_quad_fraction']:8.4f} {m2['n_flipped']:5d} {m2['mean_corner_deviation_deg']:8.2f} "
              f"{m2['mean_misalignment_deg']:7.2f} {m2['median_edge_length_over_target']:8.3f} "
              f"{m2['planarity_mean']:9.5f} {m2['planarity_max']:8.5f} {m2['n_irregular_away_from_singularities']:6d}")
        print(f"    stages: miq {m2['time_miq_s']:.2f} s ({m2['n_solves']} solves, uv flips per pass "
              f"{m2['flips_per_pass']}), isolines {m2['time_isolines_s']:.2f} s, polygonize "
              f"{m2['time_polygonize_s']:.2f} s, extraction total {m2['time_extract_s']:.2f} s")
    print("irreg*: interior vertices of valence != 4 farther than 1.5 edge lengths from a field singularity")
    name, nv, tf, tq, m1, m2 = rows[0]
    print(json.dumps({"bench": "quad", "time_s_10k": round(tf + tq, 3),
                      "interior_quad_fraction": round(m2["interior_quad_fraction"], 4),
                      "mean_corner_deviation_deg": round(m2["mean_corner_deviation_deg"], 3),
                      "mean_misalignment_deg": round(m2["mean_misalignment_deg"], 3)}))


if __name__ == "__main__":
    main()
