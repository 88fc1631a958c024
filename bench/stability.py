"""Stability bench: every shell example graph and the demo through the whole pipeline with the default
design (EN 1990 combinations, linear buckling, second-order forces with a mode-shaped imperfection,
MemberSizing 'iterative' then FEMCheck).

Run from the repo root:  .venv/bin/python bench/stability.py [--graphs graphs/demo.json ...]

Per graph: alpha_cr of every ULS combination (FEMCheck), the max utilization (second-order, every ULS
combination), the SLS ratio (max displacement / limit), the steel mass with first-order checks only
(MemberSizing's mass before its stability rounds) and with the stability design, kg per m^2 of plan, the
linear-buckling time of FEMCheck and the wall time of the run (every node runs: a private, empty
cache per graph). Ends with one JSON line
{"bench": "stability", "min_alpha_cr", "max_utilization", "max_sls_ratio", "mass_increase_vs_first_order",
"time_s_demo", "time_s_buckling_demo", "mass_demo_kg", "mass_demo_braced_kg"}; the mass increase is the
largest over the graphs. Then the demo again with MemberSizing bracing 'both' (pretensioned diagonal cables
across every quad, the same checks): its steel mass against the unbraced one (--no-bracing skips it).
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nodegraph.api import run  # noqa: E402


def node_metrics(report: dict, node_type: str) -> dict:
    for st in report["nodes"].values():
        if st.get("type") == node_type:
            return st.get("metrics", {}) or {}
    raise KeyError(node_type)


def find_node(report: dict, node_type: str) -> str:
    for nid, st in report["nodes"].items():
        if st.get("type") == node_type:
            return nid
    raise KeyError(node_type)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--graphs", nargs="*", default=None)
    ap.add_argument("--no-bracing", action="store_true", help="skip the braced demo run")
    args = ap.parse_args()
    root = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    graphs = args.graphs or (sorted(glob.glob(os.path.join(root, "graphs", "shell_*.json")))
                             + [os.path.join(root, "graphs", "demo.json")])
    rows = []
    for g in graphs:
        with tempfile.TemporaryDirectory() as cache:  # an empty cache per graph: every node runs
            t0 = time.perf_counter()
            res = run(g, cache_dir=cache)
            wall = time.perf_counter() - t0
            rep = res.report
            fem = node_metrics(rep, "FEMCheck")
            siz = node_metrics(rep, "MemberSizing")
            row = {
                "graph": os.path.basename(g), "members": fem.get("n_members"),
                "alpha_cr": fem.get("combinations"), "alpha_cr_min": fem["alpha_cr_min"],
                "alpha_cr_combination": fem.get("alpha_cr_combination"),
                "governing_combination": fem.get("governing_combination"),
                "max_utilization": fem["max_utilization"],
                "max_utilization_first_order": fem.get("max_utilization_first_order"),
                "sls_ratio": fem["sls_ratio"], "mass_kg": fem["total_mass_kg"],
                "mass_first_order_kg": siz.get("mass_first_order_kg"), "kg_per_m2": fem["kg_per_m2"],
                "stability_rounds": siz.get("stability_rounds"), "buckling_time_s": fem["buckling_time_s"],
                "wall_s": wall, "warnings": rep.get("warnings", []),
            }
            rows.append(row)
            print(f"{row['graph']}: members {row['members']}, alpha_cr min {row['alpha_cr_min']:.3f} "
                  f"({row['alpha_cr_combination']}), max util {row['max_utilization']:.3f} (governing mostly "
                  f"{row['governing_combination']}), SLS ratio {row['sls_ratio']:.3f}, mass {row['mass_kg']:.0f} kg "
                  f"(first-order {row['mass_first_order_kg']:.0f} kg), {row['kg_per_m2']:.2f} kg/m^2, "
                  f"stability rounds {row['stability_rounds']}, buckling {row['buckling_time_s']:.2f} s, "
                  f"run {wall:.1f} s", flush=True)
            for name, c in (row["alpha_cr"] or {}).items():
                if c.get("alpha_cr") is not None:
                    print(f"    {name}: alpha_cr {c['alpha_cr']:.3f}, max utilization {c['max_utilization']:.3f}")
                else:
                    print(f"    {name}: max displacement {c['max_displacement_m']:.4f} m")
            for w in row["warnings"]:
                print("    warning:", w)
    demo = [r for r in rows if r["graph"] == "demo.json"]
    braced = None
    if demo and not args.no_bracing:
        # the same demo with both diagonals of every quad braced by pretensioned cables (same checks)
        with tempfile.TemporaryDirectory() as cache:
            t0 = time.perf_counter()
            res = run(os.path.join(root, "graphs", "demo.json"), overrides={"sizing.bracing": "both"}, cache_dir=cache)
            wall = time.perf_counter() - t0
        fem = node_metrics(res.report, "FEMCheck")
        siz = node_metrics(res.report, "MemberSizing")
        braced = {"mass_kg": fem["total_mass_kg"], "cable_mass_kg": fem.get("cable_mass_kg"),
                  "tube_mass_kg": fem.get("tube_mass_kg"), "alpha_cr_min": fem["alpha_cr_min"],
                  "max_utilization": fem["max_utilization"], "cable_max_utilization": fem.get("cable_max_utilization"),
                  "sls_ratio": fem["sls_ratio"], "kg_per_m2": fem["kg_per_m2"], "converged": siz.get("converged"),
                  "n_cables": siz.get("n_cables"), "wall_s": wall, "warnings": res.report.get("warnings", [])}
        print(f"demo braced (both diagonals): mass {braced['mass_kg']:.0f} kg (tubes {braced['tube_mass_kg']:.0f}, "
              f"{braced['n_cables']} cables {braced['cable_mass_kg']:.0f}) "
              f"against {demo[0]['mass_kg']:.0f} kg unbraced; "
              f"alpha_cr {braced['alpha_cr_min']:.3f}, max util {braced['max_utilization']:.3f}, cable util "
              f"{braced['cable_max_utilization']:.3f}, SLS ratio {braced['sls_ratio']:.3f}, run {wall:.1f} s",
              flush=True)
        for name, c in (fem.get("cable_slack_fraction") or {}).items():
            print(f"    {name}: slack cables {c:.1%}")
        for w in braced["warnings"]:
            print("    warning:", w)
    out = {
        "bench": "stability",
        "min_alpha_cr": min(r["alpha_cr_min"] for r in rows),
        "max_utilization": max(r["max_utilization"] for r in rows),
        "max_sls_ratio": max(r["sls_ratio"] for r in rows),
        "mass_increase_vs_first_order": max(r["mass_kg"] / r["mass_first_order_kg"] - 1 for r in rows),
        "time_s_demo": demo[0]["wall_s"] if demo else None,
        "time_s_buckling_demo": demo[0]["buckling_time_s"] if demo else None,
        "mass_demo_kg": demo[0]["mass_kg"] if demo else None,
        "mass_demo_braced_kg": braced["mass_kg"] if braced else None,
        "graphs": {r["graph"]: {k: r[k] for k in ("alpha_cr_min", "max_utilization", "sls_ratio", "mass_kg",
                                                   "mass_first_order_kg", "kg_per_m2")} for r in rows},
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
