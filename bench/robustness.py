"""Robustness on random boundaries (issue 17): shells converge or say so, fixed heights are kept, 2D truss
members stay inside the domain and balance the loads, nothing crashes.

Cases: nodes/oracle/random_boundaries.py (seeded; shells 4-9 vertices with random support mixes and sloped
heights, 2D trusses 4-16 vertices with random self-equilibrated vertex loads; convex and non-convex,
nearly straight corners, short edges, spans 10-60 m).

Shells: graphs/demo.json with its BoundaryInput params replaced, run to FormStressOptimize (shell mode, the
demo's parameters) at the default budget (the demo's `max_iterations`, else the node's default), and twice
more with 5x that budget and 10x tighter stopping tolerances (tol, target_rtol): start 1 from the node's
initial surface, start 2 from an initial surface with twice the default rise (initial_rise_m = 0.3 x the
smaller side of the planform's bounding box; the rise also moves the reference surface of the weak
`reference` energy). Per case:
  converged   no warning from the node AND every constraint family's RMS residual within its bound (the
              node's tol; its alignment_tol for the direction families C6, C7, C7_boundary, as in its
              stopping rule) AND its `converged` metric (when it reports one) is true;
  ratio       default target / best target of the two long runs, the best among those whose families are
              all within the default run's bounds (none: no ratio);
  z error     max |z - given z| over the output vertices lying on a "fixed" edge of the given polygon
              (found geometrically from the BoundaryInput params, given z interpolated linearly along the
              edge), independent of the node's support markers;
  time        FormStressOptimize's compute time of the default run (s);
  weak eq     the default run's largest weak-form equilibrium error (nodes.formstress.check.weak_equilibrium,
              loads recomputed on the output surface; a fraction of the load each test function weighs); the
              JSON line adds its median and max over the shells as shell_weak_equilibrium_median/_max.
2D trusses: graphs/truss2d_square_shear.json with its BoundaryInput params replaced and QuadExtract's
edge_length = bounding-box size / 20, run to TrussLP. Per case, computed here from TrussLP's output
structure (V, edges, axial_force) and the case's own polygon and forces:
  outside     max distance of a member point from the closed polygon (m; shapely, 65 samples along the
              part of each member outside it; below 1e-9 x span counts as 0, rounding of gliding vertices);
  equilibrium max over nodes |sum_e f_e (x_j - x_i)/l_e + load_i| / max |load| with the user's loads
              placed at the truss nodes at the polygon's vertices (a load with no node within 1e-9 x span
              of its vertex fails the case: "load moved");
  gap         sum |f| l / layout optimum - 1 (nodes/oracle/layout.py, member adding, grid spacing
              sqrt(area / 600): an upper bound of the continuum optimum, so a negative gap is possible);
  ok          exit ok, outside = 0, equilibrium <= 1e-8, no load moved.
Crashes: a case whose subprocess dies (signal, e.g. a segfault), or raises anything but a user error
(nodegraph.errors.UserError, e.g. a NodeError), or exceeds --timeout; counted for both families.

Run: .venv/bin/python bench/robustness.py [--shells 40] [--trusses 30] [--seed 17] [--jobs 1] [--resume]
     [--long N] [--out out/robustness_cases.json] [--timeout 3600]
(--long N: the long runs only on the first N shell cases, for a quicker run; the ratio figures then come
from those N. --shell-indices / --truss-indices: run the listed case indices instead.)
Prints one row per case and ends with one JSON line.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import traceback
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHELL_TEMPLATE = ROOT / "graphs" / "demo.json"
TRUSS_TEMPLATE = ROOT / "graphs" / "truss2d_square_shear.json"
LONG_FACTOR = 5          #: long run budget / default budget
LONG_TOL_FACTOR = 0.1    #: long run stopping tolerances / default tolerances
RISE_FACTOR_2 = 0.3      #: second start: initial rise / smaller bounding-box side (node default 0.15)
LAYOUT_NODES = 600       #: layout oracle grid: about this many grid nodes (spacing sqrt(area / N))
EQ_TOL = 1e-8            #: equilibrium residual / largest load for a truss to be ok
LOAD_TOL = 1e-9          #: a load's truss node within this x span of its polygon vertex


# ---------------------------------------------------------------------------------------------- checks
def support_height_error(V, polygon, z, support, rel_tol: float = 1e-7) -> float | None:
    """Max |V_z - given z| over the vertices of V (n, 3) that lie on a "fixed" edge of the polygon (within
    rel_tol x span of the segment); the given z is linear along the edge between its vertex heights.
    None if no edge is fixed."""
    P = np.asarray(polygon, dtype=np.float64)
    n = len(P)
    zs = np.broadcast_to(np.asarray(z, dtype=np.float64), (n,))
    kinds = [support] * n if isinstance(support, str) else list(support)
    fixed = [i for i in range(n) if kinds[i] == "fixed"]
    if not fixed:
        return None
    V = np.asarray(V, dtype=np.float64)
    span = float(np.hypot(*np.ptp(P, axis=0)))
    err = 0.0
    for i in fixed:  # few polygon edges
        a, b = P[i], P[(i + 1) % n]
        d = b - a
        t = np.clip(((V[:, :2] - a) @ d) / (d @ d), 0.0, 1.0)
        dist = np.linalg.norm(V[:, :2] - (a + t[:, None] * d), axis=1)
        on = dist <= rel_tol * span
        if on.any():
            zg = (1 - t[on]) * zs[i] + t[on] * zs[(i + 1) % n]
            err = max(err, float(np.abs(V[on, 2] - zg).max()))
    return err


def max_outside(polygon, X, edges, samples: int = 65) -> float:
    """Max distance (m) of a point of a member (segment X[i]-X[j]) from the closed polygon: the parts of
    each member outside the polygon (shapely difference) sampled at ``samples`` points each."""
    import shapely

    poly = shapely.Polygon(np.asarray(polygon, dtype=np.float64))
    X = np.asarray(X, dtype=np.float64)[:, :2]
    E = np.asarray(edges, dtype=np.int64)
    if not len(E):
        return 0.0
    lines = shapely.linestrings(np.stack([X[E[:, 0]], X[E[:, 1]]], axis=1))
    out = shapely.difference(lines, poly)
    worst = 0.0
    for g in out[~shapely.is_empty(out)]:
        parts = getattr(g, "geoms", [g])
        for p in parts:
            if p.geom_type != "LineString" or p.length == 0:
                pts = shapely.points(np.asarray(p.coords)) if hasattr(p, "coords") else []
            else:
                pts = shapely.line_interpolate_point(p, np.linspace(0.0, 1.0, samples), normalized=True)
            if len(pts):
                worst = max(worst, float(shapely.distance(poly, pts).max()))
    return worst


def truss_equilibrium(polygon, forces, X, edges, axial):
    """Independent equilibrium check of a truss with the user's loads: (max residual / max |load|, largest
    distance from a loaded polygon vertex to its nearest truss node (m)). Member e = (i, j) with force f
    (tension positive) pulls node i by f (x_j - x_i) / l."""
    P = np.asarray(polygon, dtype=np.float64)
    F = np.asarray(forces, dtype=np.float64)
    X = np.asarray(X, dtype=np.float64)[:, :2]
    E = np.asarray(edges, dtype=np.int64)
    f = np.asarray(axial, dtype=np.float64)
    d = X[E[:, 1]] - X[E[:, 0]]
    u = d / np.linalg.norm(d, axis=1)[:, None]
    R = np.zeros_like(X)
    np.add.at(R, E[:, 0], f[:, None] * u)
    np.add.at(R, E[:, 1], -f[:, None] * u)
    moved = 0.0
    for k in np.flatnonzero(np.linalg.norm(F, axis=1) > 0):
        dist = np.linalg.norm(X - P[k], axis=1)
        j = int(np.argmin(dist))
        moved = max(moved, float(dist[j]))
        R[j] += F[k]
    return float(np.linalg.norm(R, axis=1).max() / np.linalg.norm(F, axis=1).max()), moved


# ---------------------------------------------------------------------------------------------- workers
#: FormStressOptimize's direction families, bounded by its alignment_tol instead of tol (docs/shell.md)
ALIGNMENT_FAMILIES = ("C6", "C7", "C7_boundary")


def _excess(rms: dict | None, tol: float | None, alignment_tol: float | None) -> float | None:
    """max over the constraint families of RMS / the family's bound (alignment_tol for ALIGNMENT_FAMILIES, tol
    otherwise); <= 1 means every family is within its bound. None without residuals or a tol."""
    if not rms or tol is None:
        return None
    worst = 0.0
    for name, v in rms.items():
        if v is None or name == "handles" or not math.isfinite(v):
            continue
        bound = alignment_tol if (name in ALIGNMENT_FAMILIES and alignment_tol is not None) else tol
        worst = max(worst, v / bound if bound > 0 else (math.inf if v > 0 else 0.0))
    return worst


def weak_equilibrium_error(graph: dict, field: dict, polygon) -> float:
    """Largest weak-form equilibrium error of a shell StressField (nodes.formstress.check.weak_equilibrium: smooth
    test functions vanishing on the boundary, each error relative to the load it weighs), with the vertex loads
    recomputed on the output surface from FormStressOptimize's resolved parameters in the graph (nodegraph.api.prepare:
    graph parameters and node defaults filled in)."""
    from nodegraph.api import prepare
    from nodes.formstress.check import weak_equilibrium
    from nodes.formstress.shell import ShellOptions
    from nodes.formstress.shell_examples import field_loads

    names = set(ShellOptions.__dataclass_fields__)
    params = {k: v for k, v in prepare(graph).params["opt"].items() if k in names}
    chk = weak_equilibrium(field["V"], field["F"], field["phi"], field_loads(field, params),
                           field["boundary_vertex"], np.asarray(polygon, dtype=np.float64))
    return chk["max_relative"]


def _classify(e: BaseException) -> tuple[str, str]:
    from nodegraph.errors import UserError

    kind = "user_error" if isinstance(e, UserError) else "crash"
    return kind, f"{type(e).__name__}: {e}"


def _run(graph, targets, overrides, cache):
    import nodegraph

    t0 = time.perf_counter()
    r = nodegraph.run(graph, overrides=overrides or None, targets=targets, cache_dir=cache)
    return r, time.perf_counter() - t0


def shell_worker(case: dict, cache: str, long_runs: bool = True) -> dict:
    from nodes.formstress.node import FormStressOptimize
    from nodes.oracle.random_boundaries import shell_graph

    g = shell_graph(json.loads(Path(case.get("template", SHELL_TEMPLATE)).read_text()), case)
    opt = g["nodes"]["opt"]["params"]
    node_params = FormStressOptimize.params
    budget_key = "max_iterations" if "max_iterations" in node_params else "iterations"
    budget = int(opt.get(budget_key, node_params[budget_key].default))
    tol = float(opt.get("tol", node_params["tol"].default)) if "tol" in node_params else None
    atol = (float(opt.get("alignment_tol", node_params["alignment_tol"].default)) if "alignment_tol" in node_params
            else tol)
    b = case["boundary"]
    P = np.asarray(b["polygon"], dtype=np.float64)
    out = {"case": case["name"], "family": "shell", "budget": budget, "tol": tol, "features": case["features"],
           "support": b["support"], "status": "ok"}

    def one(label, overrides):
        try:
            r, wall = _run(g, ["opt.field"], overrides, cache)
        except Exception as e:  # noqa: BLE001 - every failure is classified and reported
            kind, msg = _classify(e)
            return {"status": kind, "error": msg, "traceback": traceback.format_exc()[-2000:]}
        rep = r.report["nodes"]["opt"]
        m = rep["metrics"]
        warnings = list(m.get("warnings") or [])  # the node's own (the run's list repeats them with its id)
        field = r.node_outputs["opt"]["field"]
        res = m.get("max_rms_residual")
        d = {"status": "ok", "target_n_m": float(m["target_n_m"]), "iterations": m.get("iterations"),
             "max_rms_residual": res, "rms": m.get("rms"), "converged_metric": m.get("converged"),
             "reason": m.get("reason"), "warnings": list(dict.fromkeys(map(str, warnings))),
             "time_s": float(rep.get("compute_s") or m.get("time_s") or wall),
             "z_error_m": support_height_error(field["V"], b["polygon"], b["z"], b["support"]),
             "rise_m": float(np.ptp(np.asarray(field["V"])[:, 2]))}
        if label == "default":
            d["weak_equilibrium"] = weak_equilibrium_error(g, field, b["polygon"])
        d["alignment_tol"] = m.get("alignment_tol")
        d["feasible_excess"] = _excess(d["rms"], tol, atol)
        d["converged"] = bool(not d["warnings"] and d["feasible_excess"] is not None and d["feasible_excess"] <= 1.0
                              and d["converged_metric"] is not False)
        return d

    out["default"] = one("default", {})
    if out["default"]["status"] != "ok":
        out["status"] = out["default"]["status"]
        return out
    if not long_runs:
        out["ratio"] = None
        return out
    long_ov = {f"opt.{budget_key}": LONG_FACTOR * budget}
    for k in ("tol", "target_rtol"):
        if k in node_params:
            long_ov[f"opt.{k}"] = LONG_TOL_FACTOR * float(opt.get(k, node_params[k].default))
    rise0 = opt.get("initial_rise_m")
    rise2 = 2.0 * rise0 if rise0 else RISE_FACTOR_2 * float(np.ptp(P, axis=0).min())
    out["long"] = [one("long1", long_ov), one("long2", {**long_ov, "opt.initial_rise_m": rise2})]
    out["long_rise2_m"] = rise2
    # a long run counts when every family is within the DEFAULT run's bound (tol; alignment_tol for the direction
    # families), so that it is a feasible point of the same problem
    feas = [r["target_n_m"] for r in out["long"] if r["status"] == "ok"
            and (_excess(r["rms"], tol, atol) or math.inf) <= 1.0]
    out["best_target_n_m"] = min(feas) if feas else None
    out["ratio"] = out["default"]["target_n_m"] / out["best_target_n_m"] if feas else None
    if any(r["status"] == "crash" for r in out["long"]):
        out["status"] = "crash"
    return out


def truss_worker(case: dict, cache: str) -> dict:
    from nodes.oracle.layout import layout_optimize
    from nodes.oracle.random_boundaries import signed_area, truss_graph

    g = truss_graph(json.loads(Path(case.get("template", TRUSS_TEMPLATE)).read_text()), case)
    b = case["boundary"]
    P = np.asarray(b["polygon"], dtype=np.float64)
    F = np.asarray(b["forces"], dtype=np.float64)
    span = float(np.hypot(*np.ptp(P, axis=0)))
    out = {"case": case["name"], "family": "truss2d", "features": case["features"], "status": "ok"}
    try:
        r, wall = _run(g, ["truss.structure"], None, cache)
    except Exception as e:  # noqa: BLE001
        out["status"], out["error"] = _classify(e)
        out["traceback"] = traceback.format_exc()[-2000:]
        # the oracle still runs, so that the case's difficulty is known
    else:
        s = r.node_outputs["truss"]["structure"]
        m = r.report["nodes"]["truss"]["metrics"]
        X, E, f = np.asarray(s["V"]), np.asarray(s["edges"]), np.asarray(s["axial_force"])
        ell = np.linalg.norm(X[E[:, 1], :2] - X[E[:, 0], :2], axis=1)
        out_m = max_outside(P, X, E)
        eq, moved = truss_equilibrium(P, F, X, E, f)
        warnings = [w for w in r.report.get("warnings", []) if isinstance(w, str)]
        out.update({"time_s": wall, "sum_abs_f_l_n_m": float(np.sum(np.abs(f) * ell)),
                    "node_sum_abs_f_l_n_m": m.get("sum_abs_f_l_n_m"), "members": int(len(E)),
                    "outside_m": out_m if out_m > 1e-9 * span else 0.0, "outside_raw_m": out_m,
                    "equilibrium_rel": eq, "load_moved_m": moved if moved > LOAD_TOL * span else 0.0,
                    "geometry_converged": m.get("geometry_converged"), "warnings": warnings,
                    "node_times_s": {n: round(v["compute_s"], 2) for n, v in r.report["nodes"].items()}})
    try:
        h = math.sqrt(signed_area(P) / LAYOUT_NODES)
        lay = layout_optimize(P, F, h, method="adding")
        out["layout_n_m"] = float(lay["volume"])
        out["layout_nodes"] = int(lay["n_nodes"])
        out["layout_time_s"] = float(lay["time_s"])
    except Exception as e:  # noqa: BLE001 - an oracle failure is reported, not counted as a crash
        out["layout_error"] = f"{type(e).__name__}: {e}"
    if out["status"] == "ok":
        out["gap"] = out["sum_abs_f_l_n_m"] / out["layout_n_m"] - 1.0 if "layout_n_m" in out else None
        fails = []
        if out["outside_m"] > 0:
            fails.append("outside")
        if not out["equilibrium_rel"] <= EQ_TOL:
            fails.append("equilibrium")
        if out["load_moved_m"] > 0:
            fails.append("load_moved")
        out["fails"] = fails
        out["ok"] = not fails
    else:
        out["ok"], out["gap"], out["fails"] = False, None, [out["status"]]
    return out


def worker_main(case_path: str, result_path: str, cache: str) -> int:
    case = json.loads(Path(case_path).read_text())
    t0 = time.perf_counter()
    try:
        if case["family"] == "shell":
            res = shell_worker(case, cache, long_runs=case.get("long_runs", True))
        else:
            res = truss_worker(case, cache)
    except Exception as e:  # noqa: BLE001 - a bug of this bench or of the code under test, reported as a crash
        res = {"case": case["name"], "family": case["family"], "status": "crash",
               "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()[-2000:]}
    res["wall_s"] = time.perf_counter() - t0
    Path(result_path).write_text(json.dumps(res, default=float))
    return 0


# ---------------------------------------------------------------------------------------------- driver
def run_case(case: dict, tmp: Path, timeout: float, jobs: int = 1) -> dict:
    """Run one case in a subprocess with its own cache directory; a signal or timeout is a crash."""
    name = case["name"]
    cp, rp, cache = tmp / f"{name}.case.json", tmp / f"{name}.result.json", tmp / f"cache_{name}"
    cp.write_text(json.dumps(case))
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               NODEGRAPH_CACHE_DIR=str(cache))
    if jobs > 1:  # parallel cases: one BLAS thread each (unless the caller set OMP_NUM_THREADS)
        env.setdefault("OMP_NUM_THREADS", "1")
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, __file__, "--worker", str(cp), str(rp), str(cache)], env=env,
                           capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"case": case["name"], "family": case["family"], "status": "crash",
                "error": f"timeout after {timeout} s",
                "features": case["features"], "wall_s": time.perf_counter() - t0}
    if p.returncode != 0 or not rp.exists():
        return {"case": case["name"], "family": case["family"], "status": "crash", "returncode": p.returncode,
                "error": f"worker exit {p.returncode}: {p.stderr.strip().splitlines()[-1] if p.stderr.strip() else ''}",
                "stderr": p.stderr[-2000:], "features": case["features"], "wall_s": time.perf_counter() - t0}
    return json.loads(rp.read_text())


def case_key(case: dict) -> str:
    """SHA-256 over what a case's result depends on: the case (boundary, options, template path), the template
    graph's text, the code fingerprints (nodegraph.fingerprint) of the node types it uses and this script's
    source. ``--resume`` reuses a stored result only under the same key."""
    import hashlib

    from nodegraph.fingerprint import code_fingerprint
    from nodegraph.registry import default_registry

    tpl = Path(case["template"]).read_text()
    reg = default_registry()
    types = sorted({spec.get("type", "") for spec in json.loads(tpl)["nodes"].values()})
    h = hashlib.sha256(json.dumps(case, sort_keys=True, default=str).encode())
    h.update(tpl.encode())
    for t in types:
        cls = reg.get(t)
        h.update(f"{t}={code_fingerprint(cls) if cls is not None else 'unknown'}\0".encode())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()


def _fmt(x, spec=".3g"):
    return "-" if x is None else format(x, spec)


def shell_row(r: dict) -> str:
    f = r.get("features", {})
    head = (f"{r['case']:<26} {('convex' if f.get('convex') else 'nonconvex'):<9} span {f.get('span_m', 0):5.1f} m "
            f"{''.join({'fixed': 'F', 'free_z': 'z', 'none': '-'}[s] for s in r.get('support', []))}")
    d = r.get("default", {})
    if d.get("status") != "ok":
        return f"{head}  {r['status'].upper()}: {d.get('error', r.get('error'))}"
    lg = " / ".join(f"{x['target_n_m']:.4g} ({_fmt(x['max_rms_residual'], '.1e')})" if x["status"] == "ok"
                    else x["status"] for x in r.get("long", []))
    return (f"{head}  conv {'yes' if d['converged'] else 'NO '} it {d['iterations']} "
            f"res {_fmt(d['max_rms_residual'], '.1e')} "
            f"target {d['target_n_m']:.4g} long {lg} ratio {_fmt(r.get('ratio'), '.3f')} "
            f"z_err {_fmt(d['z_error_m'], '.1e')} m weak {_fmt(d.get('weak_equilibrium'), '.3f')} t {d['time_s']:.1f} s"
            + (f"  warn: {d['warnings'][0][:80]}" if d["warnings"] else ""))


def truss_row(r: dict) -> str:
    f = r.get("features", {})
    head = (f"{r['case']:<26} {('convex' if f.get('convex') else 'nonconvex'):<9} span {f.get('span_m', 0):5.1f} m "
            f"loaded {f.get('n_loaded', '?')}")
    if r["status"] != "ok":
        return f"{head}  {r['status'].upper()}: {r.get('error')}  (layout {_fmt(r.get('layout_n_m'), '.4g')})"
    return (f"{head}  {'ok' if r['ok'] else 'FAIL ' + ','.join(r['fails'])}  sum|f|l {r['sum_abs_f_l_n_m']:.4g} "
            f"layout {_fmt(r.get('layout_n_m'), '.4g')} gap {_fmt(r.get('gap'), '+.4f')} outside "
            f"{_fmt(r['outside_m'], '.2e')} m eq {r['equilibrium_rel']:.1e} load moved {r['load_moved_m']:.2g} m "
            f"t {r['time_s']:.1f} s (+ layout {_fmt(r.get('layout_time_s'), '.1f')} s)")


def summarize(shells: list[dict], trusses: list[dict]) -> dict:
    def q(v, p):
        return float(np.percentile(v, p)) if len(v) else None

    ok_sh = [r for r in shells if r.get("default", {}).get("status") == "ok"]
    ratios = [r["ratio"] for r in shells if r.get("ratio") is not None]
    zerr = [r["default"]["z_error_m"] for r in ok_sh if r["default"]["z_error_m"] is not None]
    gaps = [r["gap"] for r in trusses if r.get("gap") is not None]
    outs = [r["outside_m"] for r in trusses if r["status"] == "ok"]
    weak = [r["default"]["weak_equilibrium"] for r in ok_sh if r["default"].get("weak_equilibrium") is not None]
    return {"bench": "robustness",
            "shell_converged_fraction": ((sum(r["default"]["converged"] for r in ok_sh) / len(shells))
                                         if shells else None),
            "shell_target_ratio_median": q(ratios, 50), "shell_target_ratio_p95": q(ratios, 95),
            "max_support_height_error_m": max(zerr) if zerr else None,
            "shell_time_s_median": q([r["default"]["time_s"] for r in ok_sh], 50),
            "truss_ok_fraction": (sum(bool(r.get("ok")) for r in trusses) / len(trusses)) if trusses else None,
            "truss_gap_median": q(gaps, 50), "truss_gap_max": max(gaps) if gaps else None,
            "max_outside_m": max(outs) if outs else None,
            "crashes": sum(r["status"] == "crash" for r in shells + trusses),
            "shell_weak_equilibrium_median": q(weak, 50), "shell_weak_equilibrium_max": max(weak) if weak else None}


def failure_kinds(shells: list[dict], trusses: list[dict]) -> str:
    """One paragraph: how many cases failed how."""
    from collections import Counter

    sh = Counter()
    for r in shells:
        d = r.get("default", {})
        if r["status"] != "ok" and d.get("status") != "ok":
            sh[r["status"]] += 1
            continue
        if r["status"] == "crash":
            sh["crash in a long run"] += 1
        if not d["converged"]:
            sh["not converged"] += 1
            sh["  of which warned"] += bool(d["warnings"])
            excess = d.get("feasible_excess")
            sh["  of which a family above its bound"] += bool(excess is None or excess > 1.0)
        if d["z_error_m"] is not None and d["z_error_m"] > 1e-3:
            sh["support height error > 1 mm"] += 1
        if r.get("long") and r.get("ratio") is None:
            sh["no feasible long run (no ratio)"] += 1
    tr = Counter(k for r in trusses for k in r.get("fails", [r["status"]]))
    n_ratio = sum(r.get("ratio") is not None for r in shells)
    return (f"shells: {len(shells)} cases, {n_ratio} with a target ratio; failures: {dict(sh) or 'none'}\n"
            f"trusses: {len(trusses)} cases; failures: {dict(tr) or 'none'}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Robustness of the shell and 2D truss graphs on seeded random "
                                             "boundaries (issue 17); see the module docstring.")
    ap.add_argument("--shells", type=int, default=40, help="number of shell cases (default 40)")
    ap.add_argument("--trusses", type=int, default=30, help="number of 2D truss cases (default 30)")
    ap.add_argument("--seed", type=int, default=17, help="generator seed (default 17)")
    ap.add_argument("--jobs", type=int, default=1, help="cases run in parallel, one subprocess each (default 1)")
    ap.add_argument("--shell-indices", default=None,
                    help="comma-separated shell case indices to run instead of the first --shells (e.g. 4,5,6)")
    ap.add_argument("--truss-indices", default=None,
                    help="comma-separated 2D truss case indices to run instead of the first --trusses")
    ap.add_argument("--long", type=int, default=None,
                    help="long runs (for the target ratio) on the first N shell cases run only (default: all)")
    ap.add_argument("--shell-template", default=str(SHELL_TEMPLATE),
                    help="shell graph (a BoundaryInput 'boundary' and a FormStressOptimize 'opt'; "
                         "default graphs/demo.json)")
    ap.add_argument("--truss-template", default=str(TRUSS_TEMPLATE),
                    help="2D graph (BoundaryInput 'boundary', TrussLP 'truss'; "
                         "default graphs/truss2d_square_shear.json)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="per case, s; a case over it counts as a crash")
    ap.add_argument("--out", default=str(ROOT / "out" / "robustness_cases.json"), help="per-case results (JSON)")
    ap.add_argument("--resume", action="store_true",
                    help="reuse the results already in --out whose case, template and code are unchanged (case_key)")
    ap.add_argument("--worker", nargs=3, metavar=("CASE", "RESULT", "CACHE"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        return worker_main(*a.worker)
    sys.path.insert(0, str(ROOT))
    from nodes.oracle.random_boundaries import shell_case, truss_case

    def indices(text, n):
        return list(range(n)) if text is None else [int(i) for i in text.split(",") if i.strip()]

    sh_idx, tr_idx = indices(a.shell_indices, a.shells), indices(a.truss_indices, a.trusses)
    a.shells, a.trusses = len(sh_idx), len(tr_idx)
    cases = [shell_case(a.seed, i) for i in sh_idx] + [truss_case(a.seed, i) for i in tr_idx]
    n_long = a.shells if a.long is None else min(a.long, a.shells)
    for k, c in enumerate(cases[:a.shells]):
        c["long_runs"] = k < n_long
    for c in cases:
        c["template"] = str(Path(a.shell_template if c["family"] == "shell" else a.truss_template).resolve())
    print(f"robustness: {a.shells} shell ({n_long} with long runs) and {a.trusses} 2D truss cases, "
          f"seed {a.seed}, {a.jobs} job(s), "
          f"load {os.getloadavg()[0]:.2f}", flush=True)
    t0 = time.perf_counter()
    results = {}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    for c in cases:
        c["key"] = case_key(c)
    if a.resume and Path(a.out).exists():
        old = json.loads(Path(a.out).read_text())
        stored = {r.get("key"): r for r in old.get("shells", []) + old.get("trusses", []) if r.get("key")}
        for c in cases:
            if c["key"] in stored:
                results[c["name"]] = stored[c["key"]]
        print(f"resume: {len(results)} of {len(cases)} cases reused from {a.out}", flush=True)

    def save(complete):
        done = [results[c["name"]] for c in cases if c["name"] in results]
        Path(a.out).write_text(json.dumps({"seed": a.seed, "complete": complete,
                                           "shells": [r for r in done if r["family"] == "shell"],
                                           "trusses": [r for r in done if r["family"] != "shell"]},
                                          indent=1, default=float))

    with tempfile.TemporaryDirectory(prefix="robustness_") as tmp, ThreadPoolExecutor(max(1, a.jobs)) as ex:
        sh, tr = cases[:a.shells], cases[a.shells:]
        order = [c for pair in zip(sh, tr) for c in pair] + sh[len(tr):] + tr[len(sh):]  # both families advance
        for c in order:
            if c["name"] in results:
                r = results[c["name"]]
                print(shell_row(r) if c["family"] == "shell" else truss_row(r), flush=True)
        futs = {ex.submit(run_case, c, Path(tmp), a.timeout, a.jobs): c for c in order if c["name"] not in results}
        for fut in as_completed(futs):  # a row per case as it finishes; the file is rewritten every time
            c = futs[fut]
            r = fut.result()
            if not str(r.get("error", "")).startswith("timeout"):  # a timeout depends on the machine's load
                r["key"] = c["key"]
            results[c["name"]] = r
            print(shell_row(r) if c["family"] == "shell" else truss_row(r), flush=True)
            save(False)
    save(True)
    shells = [results[c["name"]] for c in cases if c["family"] == "shell"]
    trusses = [results[c["name"]] for c in cases if c["family"] != "shell"]
    print(f"per-case results: {a.out}; wall {time.perf_counter() - t0:.0f} s, load {os.getloadavg()[0]:.2f}")
    s = summarize(shells, trusses)
    print(failure_kinds(shells, trusses))
    print(json.dumps({k: (round(v, 6) if isinstance(v, float) else v) for k, v in s.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
