"""Fig. 13 of Kilian et al. 2017 for the shell examples: vertices, faces, variables, constraints, iterations,
time and the RMS residual per constraint set C1..C8, plus the independent weak-form equilibrium error and the
stress/curvature alignment. Paper: 16-338 s for 678-2003 vertices (Intel i5-6500); goal here: < 10 s at 1100.

Run from the repository root:  .venv/bin/python bench/fig13.py
"""
import json
import os
import resource
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from nodes.formstress.shell_examples import run_example

RUNS = [("shell_square", 900), ("shell_square", 1100), ("shell_rect_two_edges", 1100), ("shell_freeform", 1100),
        ("shell_freeform", 2000)]
SETS = ("C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8")


def main():
    rows = []
    for name, nv in RUNS:
        _, met, _, chk = run_example(name, nv)
        rows.append((name, met, chk))
    cols = [f"{n.replace('shell_', '')}" for n, _, _ in rows]
    print(f"{'':28s}" + "".join(f"{c:>16s}" for c in cols))

    def line(label, vals):
        print(f"{label:28s}" + "".join(f"{v:>16s}" for v in vals))

    line("# of vertices", [str(m["vertices"]) for _, m, _ in rows])
    line("# of faces", [str(m["faces"]) for _, m, _ in rows])
    line("# of variables", [str(m["variables"]) for _, m, _ in rows])
    line("# of constraints", [str(m["constraints"]) for _, m, _ in rows])
    line("# of iterations", [f"{m['iterations']}{'' if m['converged'] else '*'}" for _, m, _ in rows])
    line("time [s]", [f"{m['time_s']:.2f}" for _, m, _ in rows])
    for s in SETS:
        line(f"{s} rms", [("n/a" if m["rms"].get(s) is None else f"{m['rms'][s]:.1e}") for _, m, _ in rows])
    for extra in ("fixed_z", "free_edge", "pin_phi", "C7_boundary"):
        if any(extra in m["rms"] for _, m, _ in rows):
            line(f"{extra} rms", [f"{m['rms'][extra]:.1e}" if extra in m["rms"] else "-" for _, m, _ in rows])
    line("target [MN m]", [f"{m['target_n_m'] / 1e6:.3f}" for _, m, _ in rows])
    line("member mass [kg]", [f"{m['member_mass_kg']:.0f}" for _, m, _ in rows])
    line("weak equilibrium [% load]", [f"{100 * c['max_relative']:.2f}" for _, _, c in rows])
    line("alignment mean/p95 [deg]", [f"{m['alignment_mean_deg']:.2f}/{m['alignment_p95_deg']:.2f}"
                                      for _, m, _ in rows])
    line("sigma min/max [kN/m]", [f"{m['sigma_min_n_per_m'] / 1e3:.0f}/{m['sigma_max_n_per_m'] / 1e3:.0f}"
                                  for _, m, _ in rows])
    print("(* = stopped at the iteration limit; weak equilibrium: max over smooth test functions of "
          "|sum psi r| / sum |psi| W)")
    print(f"load average: {os.getloadavg()}")
    t1100 = [m["time_s"] for n, m, _ in rows if n == "shell_square" and m["vertices"] in range(1000, 1250)]
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    max_rms = max(float(max(m["rms"][s] for s in SETS if m["rms"].get(s) is not None)) for _, m, _ in rows)
    print(json.dumps({"bench": "fig13", "time_s_1100": round(t1100[0], 3), "max_rms_residual": max_rms,
                      "peak_memory_mb": round(peak, 1)}))


if __name__ == "__main__":
    main()
