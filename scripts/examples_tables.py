"""Print the figure tables of docs/examples.md from fresh runs of the example graphs.

    .venv/bin/python scripts/examples_tables.py [--images [GRAPH ...]] [--extra] [--out DIR]

Every graph runs as ``nodegraph run graphs/<graph>.json --out DIR/<run> --cache-dir <new empty folder>`` in
its own process (so every node computes and the node times are cold, like ``--no-cache``), and this script
reads back the run's report.json and output records.
Each table row is formatted from that run's report (node metrics, wall times) or its output records
(member lengths, forces, heights); nothing is typed in. ``--images`` also renders the previews
(docs/img/<graph>.png) with the commands given in docs/examples.md, optionally only for the named graphs;
``--extra`` adds the variant runs that the prose of docs/examples.md quotes. A documentation tool, not a
test: it asserts nothing.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import nodegraph
from nodegraph.api import prepare
from nodegraph.types import get_type
from nodes.boundary import make_boundary
from nodes.fem import G_ACC

ROOT = Path(__file__).resolve().parents[1]
NODEGRAPH = str(Path(sys.executable).parent / "nodegraph")
SHELLS = ("shell_square", "shell_rect_two_edges", "shell_freeform", "shell_handle")
TRUSSES = ("truss2d_bridge", "truss2d_square_shear")
# the handle comparison: run name -> overrides of graphs/shell_handle.json, preview image and its size
HANDLE_VARIANTS = {"handle_free": ({"opt.handles": None}, "shell_handle_free", (900, 600)),
                   "handle_high": ({"opt.handles": [[12.0, 8.0, 3.5]]}, "shell_handle_high", (900, 600))}
# runs quoted in the prose: (name, graph, overrides, run their percentages refer to)
SPLIT = {"planar.split_boundary_cells": "supported", "planar.split_singular_faces": True}
EXTRA = (("square_split", "shell_square", SPLIT, "shell_square"),
         ("freeform_split", "shell_freeform", SPLIT, "shell_freeform"),
         ("handle_split", "shell_handle", SPLIT, "shell_handle"),
         ("freeform_mw26", "shell_freeform", {"member_weight": 26.0}, "shell_freeform"),
         ("handle_free_tw", "shell_handle", {"opt.handles": None, "opt.target_weight": 0.01}, "handle_free"),
         ("handle_2.5_tw", "shell_handle", {"opt.handles": [[12.0, 8.0, 2.5]], "opt.target_weight": 0.01},
          "handle_free_tw"),
         ("handle_5.5_tw", "shell_handle", {"opt.handles": [[12.0, 8.0, 5.5]], "opt.target_weight": 0.01},
          "handle_free_tw"))
# the layout oracle of bench/michell2d.py at the grid of its finest documented value (docs/benchmarks.md:
# target 550 grid nodes, h = sqrt(area / 550))
ORACLE_GRID_NODES = 550
NODE_TIME_ORDER = ("boundary", "strip", "opt", "cross", "quads", "planar", "truss", "sizing", "fem", "usd")


class Run:
    """One cold run, ``nodegraph run graphs/<graph>.json --out DIR --cache-dir <new empty folder>`` in its own
    process (like the --no-cache runs of docs/examples.md): its report.json, its output records
    (``out["structure"]``, ...), the resolved node parameters, the boundary record and the load average."""

    def __init__(self, name, graph, overrides, out_root, render=None):
        self.name, self.graph, self.overrides = name, graph, dict(overrides or {})
        self.params = prepare(nodegraph.load_graph(ROOT / "graphs" / f"{graph}.json"), self.overrides).params
        bp = self.params["boundary"]
        self.boundary = make_boundary(bp["polygon"], z=bp["z"], support=bp["support"], forces=bp["forces"])
        out = Path(out_root) / name
        sets = [a for k, v in self.overrides.items() for a in ("--set", f"{k}={json.dumps(v)}")]
        self.load, self.t0 = os.getloadavg()[0], time.time()
        with tempfile.TemporaryDirectory(prefix="examples-cache-") as cache:
            subprocess.run([NODEGRAPH, "run", f"graphs/{graph}.json", "--out", str(out), "--cache-dir", cache,
                            "--quiet", *sets],
                           cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
            self.t1 = time.time()
            self.report = json.loads((out / "report.json").read_text())
            self.out = {f.stem: load_record(f) for f in out.glob("*.npz")}
            if render is not None:
                render(self, cache)
        print(f"ran {name} in {self.report['wall_s']:.1f} s (load {self.load:.2f})", file=sys.stderr, flush=True)

    def m(self, node):
        return self.report["nodes"][node]["metrics"]

    def version(self, node):
        n = self.report["nodes"][node]
        return n["type"], n["version"]


def load_record(path):
    """An output file (.npz) of a run folder, decoded to the record the node returned."""
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k not in ("__type__", "__meta__")}
        type_name, meta = (str(z[k].reshape(-1)[0]) for k in ("__type__", "__meta__"))
    return get_type(type_name).decode(arrays, json.loads(meta))


# ---------------------------------------------------------------------------------------------- helpers

def lengths(st):
    V, E = np.asarray(st["V"]), np.asarray(st["edges"])
    return np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)


def sum_abs_nl(st, axial):
    return float((np.abs(axial) * lengths(st)).sum())


def pct(x, ref, digits=0):
    d = 100.0 * (x / ref - 1.0)
    return f"{'+' if d >= 0 else '−'}{abs(d):.{digits}f} %"


def plural(n, word, many=None):
    return f"{n} {word if n == 1 else (many or word + 's')}"


def table(rows, head=("figure", "value")):
    def line(cells):
        return "|" + "|".join(f" {c} " if c != "" else " " for c in cells) + "|"
    return "\n".join([line(head), "|" + "---|" * len(head)] + [line(row) for row in rows])


def node_times(run):
    nodes = run.report["nodes"]
    order = [n for n in NODE_TIME_ORDER if n in nodes] + [n for n in nodes if n not in NODE_TIME_ORDER]
    return ", ".join(f"{n} {nodes[n]['wall_s']:.2f}" for n in order)


def handle_z(run, xy):
    """Height of the design surface at the field vertex nearest to the handle's (x, y), and that vertex."""
    V = np.asarray(run.out["field"]["V"])
    i = int(np.argmin(((V[:, :2] - np.asarray(xy[:2])) ** 2).sum(axis=1)))
    return float(V[i, 2]), V[i, :2]


def fso_cell(run):
    o = run.m("opt")
    return o["iterations"], o["reason"], o["max_rms_residual"]


# -------------------------------------------------------------------------------------------- the tables

def shell_rows(run):
    b, o, q, p, s, f = (run.m(n) for n in ("boundary", "opt", "quads", "planar", "sizing", "fem"))
    st = run.out["structure"]
    sz = run.out["sizing"]
    L = lengths(st)
    weld = f" ({plural(p['n_welded_members'], 'collapsed member')} welded)" if p.get("n_welded_members") else ""
    assumed = run.params["planar"]["member_weight_n_per_m"]
    return [
        ("triangulation (BoundaryInput)", f"{b['vertices']} vertices, {b['faces']} faces"),
        ("FormStressOptimize", (f"{o['iterations']} iterations ({o['reason']}), max RMS residual "
                               f"{o['max_rms_residual']:.1e}, rise {o['rise_m']:.2f} m")),
        ("target v_total (N·m)", f"{o['target_n_m']:.3e}"),
        ("continuous mass estimate (kg)", (f"{o['member_mass_kg']:.0f} (target · ρ / 235 MPa, FormStressOptimize); "
                                          f"{s['continuous_mass_kg']:.0f} (Σ\\|N\\|ℓρ/f_y at the planarized "
                                          f"structure, {sz['grade']})")),
        ("quad mesh (Planarize)", (f"{p['n_quads']} quads of {p['n_faces']} faces "
                                  f"({plural(p['n_non_quads'], 'boundary polygon')}), {p['n_vertices']} vertices, "
                                  f"{plural(q['n_singularities'], 'singularity', 'singularities')}")),
        ("members", f"{len(L)}, total length {L.sum():.0f} m, mean {L.mean():.2f} m{weld}"),
        ("sized mass (kg)", (f"{s['total_mass_kg']:.0f} (CHS {sz['grade']}, "
                             f"{plural(s['iterations'], 'strength round')}, "
                            f"{plural(s['displacement_rounds'], 'displacement round')}, converged {s['converged']})")),
        ("sized weight per length (N/m)",
         f"{s['total_mass_kg'] * G_ACC / L.sum():.1f} (Planarize assumed {assumed:g})"),
        ("max utilization", f"{f['max_utilization']:.3f}"),
        ("axial energy fraction", f"{f['axial_energy_fraction']:.4f}"),
        ("max displacement / limit (m)", (f"{f['max_displacement_m']:.4f} / {f['displacement_limit_m']:.4f} "
                                         f"({f['displacement_ratio']:.2f})")),
        ("planarity max / mean after Planarize", (f"{p['planarity_max']:.1e} / {p['planarity_mean']:.1e} "
                                                 f"(input max {p['planarity_input_max']:.1e})")),
        ("equilibrium residual", (f"{p['equilibrium_residual_max_n']:.2g} N max = "
                                 f"{p['equilibrium_residual_rel_max']:.1e} of the total load")),
        ("Hausdorff distance to the optimized surface / span", (f"{100 * p['hausdorff_rel_span']:.2f} % "
                                                                 f"({p['hausdorff_m']:.3f} m)")),
        ("Planarize accepted", accepted_cell(run)),
        ("mean vertex movement", (f"{p['mean_movement_m']:.3f} m = {100 * p['mean_movement_rel']:.1f} % of the "
                                 f"mean edge length")),
        ("node times (s)", f"{node_times(run)}; total {run.report['wall_s']:.1f}"),
    ]


def accepted_cell(run):
    """Planarize's acceptance (targets met, no collapsed member) and the welded members, from the metrics."""
    p = run.m("planar")
    weld = p.get("n_welded_members", 0)
    if p["accepted"]:
        return "yes (attempt 1)" if p.get("attempt_used", 1) == 1 else f"yes (attempt {p['attempt_used']})"
    why = "targets met, " if p["meets_targets"] else "**targets missed**, "
    return (f"no: {why}{plural(weld, 'collapsed member')} welded (attempt {p.get('attempt_used', 1)} of "
            f"{len(p.get('attempts', [])) or 1} kept; the run warns)")


def shell_notes(run):
    """Figures the prose around the tables quotes."""
    p, s, f = run.m("planar"), run.m("sizing"), run.m("fem")
    st = run.out["structure"]
    notes = [(f"Planarize projection {p['projection']!r}, attempt {p.get('attempt_used')} of "
             f"{len(p.get('attempts', [])) or 1}, {p.get('n_welded_members', 0)} welded, "
             f"{p.get('n_collapsed_members', 0)} collapsed (< 1e-2 L) left; displacement "
             f"{f['displacement_ratio']:.2f} × limit after {plural(s['displacement_rounds'], 'displacement round')}")]
    sz = run.out["sizing"]
    small = np.argmin(sz["area"])
    notes.append(f"sized / continuous mass {s['total_mass_kg'] / s['continuous_mass_kg']:.2f}; smallest section used "
                 f"{sz['section'][small]} for {100 * np.mean(sz['section'] == sz['section'][small]):.0f} % of the "
                 f"members; median member utilization {np.median(sz['utilization']):.2f}")
    bd = run.boundary
    P, sup = np.asarray(bd["polygon"]), np.asarray(bd["support"])
    V, E, N = np.asarray(st["V"]), np.asarray(st["edges"]), np.asarray(st["axial_force"])
    for j in np.flatnonzero(sup == 0):  # unsupported polygon edges: the force in their edge members
        a, b = P[j], P[(j + 1) % len(P)]
        t = (V[:, :2] - a) @ (b - a) / ((b - a) @ (b - a))
        d = np.linalg.norm(V[:, :2] - (a + t[:, None] * (b - a)), axis=1)
        on = (d < 1e-6 * np.linalg.norm(b - a)) & (t > -1e-9) & (t < 1 + 1e-9)
        k = np.flatnonzero(on[E[:, 0]] & on[E[:, 1]])
        if len(k):
            tm = t[E[k]].mean(axis=1)
            notes.append(f"unsupported edge {j} ({a.tolist()} → {b.tolist()}): {len(k)} members, "
                         f"{N[k].min() / 1e3:.1f} to {N[k].max() / 1e3:.1f} kN, median {np.median(N[k]) / 1e3:.1f} kN, "
                         f"first {N[k[np.argmin(tm)]] / 1e3:.1f} kN, last {N[k[np.argmax(tm)]] / 1e3:.1f} kN "
                         "(tension +)")
    return notes


def handle_comparison(lower, free, high):
    xy = lower.params["opt"]["handles"][0]
    runs = (lower, free, high)
    tz = [r.params["opt"]["handles"][0][2] if r.params["opt"]["handles"] else None for r in runs]
    target = [r.m("opt")["target_n_m"] for r in runs]
    nl = [sum_abs_nl(r.out["structure"], r.out["structure"]["axial_force"]) for r in runs]
    nl_fem = [sum_abs_nl(r.out["structure"], r.out["fem"]["axial_force"]) for r in runs]
    mass = [r.m("sizing")["total_mass_kg"] for r in runs]

    def rel(v, i, fmt):
        return f"{v[i]:{fmt}}" + ("" if i == 1 else f" ({pct(v[i], v[1])})")

    cols = []
    for i, r in enumerate(runs):
        it, reason, rms = fso_cell(r)
        s, f = r.m("sizing"), r.m("fem")
        cols.append([
            f"{tz[i] if tz[i] is not None else '—'} / {handle_z(r, xy)[0]:.2f}",
            f"{it} it. ({reason}), RMS {rms:.1e}",
            rel(target, i, ".3e"), rel(nl, i, ".3e"), f"{nl_fem[i]:.3e}",
            f"{r.m('opt')['member_mass_kg']:.0f}", rel(mass, i, ".0f"),
            f"{s['displacement_rounds']}, {s['max_utilization']:.3f}", f"{s['n_members']}",
            f"{f['axial_energy_fraction']:.3f}",
            f"{f['max_displacement_m']:.3f} / {f['displacement_limit_m']:.3f}",
            f"{100 * r.m('planar')['hausdorff_rel_span']:.2f} %",
            f"{100 * r.m('planar')['mean_movement_rel']:.1f} %"])
    labels = ("handle target z / reached z (m)", "FormStressOptimize", "target v_total (N·m)",
              "Σ\\|N\\|ℓ of the final structure (N·m)", "Σ\\|N\\|ℓ, FEM axial forces (N·m)",
              "continuous mass, FormStressOptimize (kg)", "sized mass (kg)",
              "sizing: displacement rounds, max utilization", "members", "axial energy fraction",
              "max displacement / limit (m)", "Hausdorff distance to the optimized surface / span",
              "mean vertex movement (Planarize)")
    rows = [(lab, *(c[k] for c in cols)) for k, lab in enumerate(labels)]
    z_free, vxy = handle_z(free, xy)
    notes = [(f"handle vertex nearest to {xy[:2]}: ({vxy[0]:.2f}, {vxy[1]:.2f}); free surface there {z_free:.2f} m, "
             f"free rise {free.m('opt')['rise_m']:.2f} m")]
    for r in runs:
        N = np.abs(r.out["structure"]["axial_force"])
        notes.append(f"{r.name}: {int((N > 1e5).sum())} members above 100 kN, max {N.max() / 1e3:.0f} kN, "
                     f"95th percentile {np.percentile(N, 95) / 1e3:.0f} kN")
    return table(rows, ("", "handle lower (graph)", "no handle", "handle higher")), notes


def shell_summary(runs):
    tol = {n: runs[n].params["opt"]["tol"] for n in SHELLS}
    cells = {}
    for n in SHELLS:
        r = runs[n]
        it, reason, rms = fso_cell(r)
        s, f, p = r.m("sizing"), r.m("fem"), r.m("planar")
        if reason == "converged":
            conv = f"yes ({it} it.)"
        elif rms > tol[n]:
            conv = f"**no** ({it} it., max RMS {rms:.1e} > tol {tol[n]:.0e})"
        else:
            conv = (f"stops at the {it}-iteration limit (max RMS {rms:.1e} < tol; the step / target-change "
                    f"criteria not met)")
        ok = s["converged"] and f["max_utilization"] <= 1 + 1e-9 and f["displacement_ratio"] <= 1 + 1e-9
        gov = " (displacement-governed)" if s["displacement_rounds"] else ""
        hd = 100 * p["hausdorff_rel_span"]
        L = lengths(r.out["structure"]).sum()
        cells[n] = [f"{r.report['wall_s']:.1f}", conv, f"{f['axial_energy_fraction']:.3f}",
                    ("yes" if ok else "**no**") + gov, f"{p['planarity_max']:.0e}",
                    f"{p['equilibrium_residual_rel_max']:.0e}",
                    f"{hd:.2f} % (yes)" if hd <= 0.5 else f"**{hd:.2f} % (no)**",
                    accepted_cell(r), f"{p['n_quads']} of {p['n_faces']}",
                    f"{s['total_mass_kg'] * G_ACC / L:.1f}"]
    labels = ("full graph run time (s, `--no-cache`)", "form optimization converged", "axial energy fraction ≥ 90 %",
              "utilization ≤ 1, displacement ≤ span/300", "planarity max after Planarize",
              "equilibrium residual / total load", "Hausdorff distance to the optimized surface ≤ 0.5 % of the span",
              "Planarize accepted", "faces that are quads", "sized member weight 10–25 N/m")
    rows = [(lab, *(cells[n][k] for n in SHELLS)) for k, lab in enumerate(labels)]
    return table(rows, ("", "square", "rect_two_edges", "freeform", "handle"))


def truss_rows(run):
    from nodes.oracle.layout import layout_optimize

    b, o, q, t = (run.m(n) for n in ("boundary", "opt", "quads", "truss"))
    bd = run.boundary
    t0 = time.perf_counter()
    oracle = layout_optimize(bd["polygon"], bd["forces"], float(np.sqrt(b["area_m2"] / ORACLE_GRID_NODES)))
    print(f"  layout oracle {oracle['n_nodes']} nodes: {oracle['volume']:.4e} N·m "
          f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr, flush=True)
    conv = "converged" if t["geometry_converged"] else f"not converged, trust radius {t['geometry_final_radius']:.1g}"
    rows = [
        ("triangulation (vertices / faces)", f"{b['vertices']} / {b['faces']}"),
        ("target ∫(abs σ₁ + abs σ₂) dA (N·m)", f"{o['target_N_m']:.3e}"),
        ("quads: interior quad fraction, mean corner deviation, mean misalignment",
         f"{q['interior_quad_fraction']:.3f}, {q['mean_corner_deviation_deg']:.2f}°, "
         f"{q['mean_misalignment_deg']:.2f}°"),
        ("Σ abs(f)ℓ: Planarize's forces / LP at Planarize's geometry / geometry optimized (N·m)",
         f"{t['sum_abs_f_l_before_n_m']:.3e} / {t['sum_abs_f_l_fixed_geometry_n_m']:.3e} / {t['sum_abs_f_l_n_m']:.3e}"),
        ("against the optimum / layout oracle", f"{t['sum_abs_f_l_n_m'] / oracle['volume']:.3f}"),
        ("members (cell diagonals used)", f"{t['n_members']} ({t['n_diagonals_used']})"),
        ("geometry optimization: steps, mean / max vertex move (× mean member length)",
         f"{t['geometry_steps']} ({conv}), {t['mean_movement_rel']:.2f} / {t['max_movement_rel']:.2f}"),
        ("steel mass, fully stressed at 235 MPa (kg)", f"{t['mass_kg']:.2f}"),
        ("equilibrium residual / total load", f"{t['equilibrium_residual_rel_max']:.1e}"),
        ("node times (s), cold run", node_times(run)),
    ]
    p = run.m("planar")
    return rows, [f"layout oracle ({oracle['n_nodes']} grid nodes): {oracle['volume']:.4e} N·m",
                  (f"Planarize projection {p['projection']!r}, {p.get('n_welded_members', 0)} welded member(s), "
                  f"{p['n_members']} members before TrussLP's cell diagonals")]


def extra_line(r, ref):
    """One line of figures of a variant run; (± %) against the run ``ref``."""
    o, s, f, p = r.m("opt"), r.m("sizing"), r.m("fem"), r.m("planar")
    st = r.out["structure"]
    L = lengths(st)
    nl, nl_ref = (sum_abs_nl(x.out["structure"], x.out["structure"]["axial_force"]) for x in (r, ref))
    t_ref, m_ref = ref.m("opt")["target_n_m"], ref.m("sizing")["total_mass_kg"]
    hz = ""
    if r.graph == "shell_handle":
        xy = prepare(nodegraph.load_graph(ROOT / "graphs" / "shell_handle.json")).params["opt"]["handles"][0]
        hz = f", z at the handle point {handle_z(r, xy)[0]:.2f} m"
    rms = ", ".join(f"{k} {v:.1e}" for k, v in sorted(o["rms"].items(), key=lambda kv: -kv[1]) if v > 0)
    return (f"- {r.name} ({r.graph}, {r.overrides}; % against {ref.name}): {r.m('boundary')['vertices']} vertices, "
            f"{o['iterations']} it. "
            f"({o['reason']}), RMS {rms}; rise "
            f"{o['rise_m']:.2f} m{hz}; target {o['target_n_m']:.3e} N·m ({pct(o['target_n_m'], t_ref, 1)}); "
            f"Σ|N|ℓ {nl:.3e} N·m ({pct(nl, nl_ref, 1)}); sized {s['total_mass_kg']:.1f} kg "
            f"({pct(s['total_mass_kg'], m_ref, 2)}) = {s['total_mass_kg'] * G_ACC / L.sum():.1f} N/m, max utilization "
            f"{f['max_utilization']:.2f}, displacement {f['max_displacement_m']:.3f} / "
            f"{f['displacement_limit_m']:.3f} m "
            f"({f['displacement_ratio']:.2f}, {plural(s['displacement_rounds'], 'displacement round')}), axial energy "
            f"fraction {f['axial_energy_fraction']:.3f}; {p['n_quads']} quads of {p['n_faces']} faces, "
            f"{p['n_members']} members; Hausdorff / span {100 * p['hausdorff_rel_span']:.2f} % "
            f"({pct(p['hausdorff_rel_span'], ref.m('planar')['hausdorff_rel_span'])}), mean vertex movement "
            f"{100 * p['mean_movement_rel']:.1f} %; Planarize accepted {str(p['accepted']).lower()} "
            f"({p.get('n_welded_members', 0)} welded)")


# ------------------------------------------------------------------------------------------------ images

def shell_renderer(png, window_size):
    def render(run, _cache):
        import viewer

        o = run.out
        viewer.show({"Structure": o["structure"], "Sizing": o["sizing"], "FEMResult": o["fem"]},
                    screenshot=str(ROOT / png), window_size=window_size)
    return render


def truss_renderer(png):
    def render(run, cache):  # the CLI command of docs/examples.md, on this run's cache (every node a hit)
        subprocess.run([str(Path(sys.executable).parent / "nodegraph"), "view", f"graphs/{run.graph}.json",
                        "--node", "truss", "--screenshot", png, "--cache-dir", cache, "--quiet"],
                       cwd=ROOT, check=True, stdout=sys.stderr)
    return render


# -------------------------------------------------------------------------------------------------- main

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--images", nargs="*", metavar="GRAPH", help="render docs/img/<graph>.png (all, or these graphs; "
                    "shell_handle includes its two variants)")
    ap.add_argument("--extra", action="store_true", help="also the variant runs quoted in the prose")
    ap.add_argument("--out", default="out/examples_tables", help="folder for the runs' outputs and report.json")
    args = ap.parse_args(argv)
    img = set(SHELLS + TRUSSES) if args.images == [] else set(args.images or ())

    runs = {}
    for g in SHELLS:
        runs[g] = Run(g, g, None, args.out, shell_renderer(f"docs/img/{g}.png", (1200, 800)) if g in img else None)
    for name, (ov, png, ws) in HANDLE_VARIANTS.items():
        runs[name] = Run(name, "shell_handle", ov, args.out,
                         shell_renderer(f"docs/img/{png}.png", ws) if "shell_handle" in img else None)
    for g in TRUSSES:
        runs[g] = Run(g, g, None, args.out, truss_renderer(f"docs/img/{g}.png") if g in img else None)
    extra = [Run(n, g, ov, args.out) for n, g, ov, _ in EXTRA] if args.extra else []
    loads = [r.load for r in (*runs.values(), *extra)] + [os.getloadavg()[0]]

    allruns = (*runs.values(), *extra)
    t0, t1 = min(r.t0 for r in allruns), max(r.t1 for r in allruns)
    vers = {}
    for r in runs.values():
        for nid in r.report["nodes"]:
            typ, v = r.version(nid)
            vers[typ] = v
    fmt = "%H:%M:%S"
    print(f"runs at {time.strftime(fmt, time.gmtime(t0))}–{time.strftime(fmt, time.gmtime(t1))} UTC on "
          f"{time.strftime('%Y-%m-%d', time.gmtime(t0))}, each graph in its own process with an empty cache ("
          + ", ".join(f"{k} v{v}" for k, v in sorted(vers.items())) +
          f"), load average {min(loads):.1f}–{max(loads):.1f} on {os.cpu_count()} cores\n")
    for g in SHELLS:
        print(f"### {g}\n\n{table(shell_rows(runs[g]))}\n")
        print("\n".join(f"- {n}" for n in shell_notes(runs[g])) + "\n")
    tab, notes = handle_comparison(runs["shell_handle"], runs["handle_free"], runs["handle_high"])
    print(f"### shell_handle comparison\n\n{tab}\n\n" + "\n".join(f"- {n}" for n in notes) + "\n")
    print(f"### shell summary\n\n{shell_summary(runs)}\n")
    for g in TRUSSES:
        rows, notes = truss_rows(runs[g])
        print(f"### {g}\n\n{table(rows)}\n\n" + "\n".join(f"- {n}" for n in notes) + "\n")
    print(f"done in {time.time() - t0:.0f} s", file=sys.stderr)
    if extra:
        runs.update({r.name: r for r in extra})
        print("### variant runs quoted in the prose\n\n" + "\n".join(extra_line(r, runs[ref]) for r, (*_, ref)
                                                                      in zip(extra, EXTRA)))


if __name__ == "__main__":
    main()
