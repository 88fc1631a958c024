"""FEMCheck benchmark: our rigid-jointed frame solver against PyNite (accuracy) and its time on 5000+ members.

Run from the repository root:  .venv/bin/python bench/fem.py [--structure saved_structure.npz ...]
Prints a table, then one JSON line {"bench": "fem", "time_s_5000": ..., "max_rel_diff_vs_pynite": ...}.

* accuracy: three frames (skew space frame with distributed loads, flat beam grid on fixed edges, a
  funicular quad gridshell with CHS sections from MemberSizing, self-weight + area load); max relative
  difference max|ours - PyNite| / max|PyNite| over displacements, rotations, end forces and end moments (global
  axes), and the relative residual |K u - F| / |F| of both solutions on the free DOFs. PyNite is slow
  (O(nodes x members) setup), so the gridshell here is moderate (16 x 16 cells).
* ``--structure FILE.npz`` (repeatable) adds saved Structure records (np.savez of the record's fields, e.g.
  a Planarize output of the full pipeline) to the PyNite comparison, sized with MemberSizing's iterative mode.
* time: the FEMCheck node (loads, assembly, factorization, end forces, energy split, EC3 utilization) on a
  50 x 50 funicular gridshell with 5100 members; best of 3 runs (the machine is shared).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))

from test_fem_pynite import plate_grid, pynite_frame, rel_diff, space_frame
from test_fem_structures import funicular_gridshell

from nodegraph.testing import run_node
from nodes.fem import (
    FEMCheck,
    assemble_frame,
    frame_sections,
    load_vector,
    solve_frame,
    structure_load_cases,
    support_dofs,
)
from nodes.sizing import size_iterative, size_members


def compare(name, V, edges, sections, supports, loads, q):
    t0 = time.perf_counter()
    ours = solve_frame(V, edges, sections, supports, loads, q)
    t1 = time.perf_counter()
    u_p, f_p = pynite_frame(V, edges, sections, supports, loads, q)
    t2 = time.perf_counter()
    u, f = ours["u"][0], ours["end_forces_global"][0]
    # residual |K u - F| / |F| on the free DOFs, for both solutions
    K = assemble_frame(V, edges, sections)["K"]
    F = load_vector(V, edges, loads, q)[0]
    free = ~np.asarray(supports).ravel()
    res = [np.linalg.norm((K @ x.ravel() - F)[free]) / np.linalg.norm(F[free]) for x in (u, u_p)]
    fi, mi = np.r_[0:3, 6:9], np.r_[3:6, 9:12]
    d = {"u": rel_diff(u[:, :3], u_p[:, :3]), "rot": rel_diff(u[:, 3:], u_p[:, 3:]),
         "force": rel_diff(f[:, fi], f_p[:, fi]), "moment": rel_diff(f[:, mi], f_p[:, mi])}
    print(f"{name:<28} {len(V):>6} {len(edges):>7} {d['u']:>10.1e} {d['rot']:>10.1e} {d['force']:>10.1e} "
          f"{d['moment']:>10.1e} {res[0]:>9.1e} {res[1]:>9.1e} {t1 - t0:>9.3f} {t2 - t1:>9.2f}")
    return max(d.values())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--structure", action="append", default=[], help="saved Structure record (.npz) to compare")
    args = ap.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores, shared machine)")
    print()
    print(f"{'frame':<28} {'nodes':>6} {'members':>7} {'u':>10} {'rot':>10} {'force':>10} {'moment':>10} "
          f"{'res ours':>9} {'res PyN':>9} {'ours s':>9} {'PyNite s':>9}")
    diffs = []
    V, edges, sec, sup, P, q = space_frame()
    sec = dict(sec, Iz=sec["Iy"])
    diffs.append(compare("skew space frame", V, edges, sec, sup, P, q))
    V, edges, idx = plate_grid(12, 8)
    m = len(edges)
    sec = {"A": np.full(m, 3e-3), "Iy": np.full(m, 1.2e-5), "Iz": np.full(m, 1.2e-5), "J": np.full(m, 2.4e-5),
           "E": 210e9, "G": 81e9}
    sup = np.zeros((len(V), 6), bool)
    sup[idx[0]] = sup[idx[-1]] = True
    P = np.zeros((len(V), 6))
    P[:, 2] = -5e3
    q = np.zeros((m, 3))
    q[:, 2] = -250.0
    diffs.append(compare("flat grid, fixed edges", V, edges, sec, sup, P, q))
    s = funicular_gridshell(nx=16, ny=16, lx=24.0, ly=24.0, rise=4.0)
    sz = size_members(s)
    L = sz["length"]
    sec = frame_sections(sz, L)
    _, P, q = structure_load_cases(s, sec["mass_per_m"])
    diffs.append(compare("funicular gridshell 16x16", s["V"], s["edges"], sec, support_dofs(s), P[0], q[0]))
    for path in args.structure:
        st = dict(np.load(path))
        st["area_load_n_per_m2"] = float(st["area_load_n_per_m2"])
        sz = size_iterative(st)
        sec = frame_sections(sz, sz["length"])
        _, P, q = structure_load_cases(st, sec["mass_per_m"])
        diffs.append(compare(os.path.basename(path)[:28], st["V"], st["edges"], sec, support_dofs(st), P[0], q[0]))
    max_diff = max(diffs)

    print()
    s = funicular_gridshell(nx=50, ny=50, lx=50.0, ly=50.0, rise=6.0)
    sz = size_members(s)
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        _out, metrics = run_node(FEMCheck, inputs={"structure": s, "sizing": sz})
        times.append(time.perf_counter() - t0)
    t = min(times)
    print(f"FEMCheck node, funicular gridshell 50x50: {len(s['V'])} nodes, {len(s['edges'])} members, "
          f"{metrics['n_free_dof']} free DOF, solver {metrics['solver']}")
    print(f"  times (s): {', '.join(f'{x:.3f}' for x in times)}  -> best {t:.3f} s")
    print(f"  axial energy fraction {metrics['axial_energy_fraction']:.4f}, max utilization "
          f"{metrics['max_utilization']:.3f} (axial sizing), max displacement {metrics['max_displacement_m']:.4f} m "
          f"(limit {metrics['displacement_limit_m']:.4f} m)")
    print(f"load average at end: {os.getloadavg()[0]:.2f}")
    print(json.dumps({"bench": "fem", "time_s_5000": round(t, 4), "max_rel_diff_vs_pynite": float(f"{max_diff:.3e}")}))


if __name__ == "__main__":
    main()
