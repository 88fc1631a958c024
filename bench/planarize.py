"""Benchmark of Planarize (issue 6) against ``igl.planarize_quad_mesh`` (planarity only).

Run from the repository root: ``.venv/bin/python bench/planarize.py``.

Cases (all perturbed so that they are neither planar nor in equilibrium):

* ``barrel 45x45``: 2025 quads, barrel vault on a 10 m square supported on two edges, smooth 1 cm bump
  (the ``time_s_2000`` case);
* ``dome 30x30``: 900 quads, paraboloid dome fixed all round, sampled without perturbation (nearly in
  equilibrium already, the situation of a mesh from the optimized pipeline);
* ``pipeline dome`` / ``pipeline saddle``: StressField presets of ``nodes.quad.synthetic`` (principal
  curvature field of a dome / saddle over a 4 m square) -> CrossField -> QuadExtract (edge 0.09 m,
  about 2000 faces incl. boundary triangles and pentagons) -> Planarize with the design surface. These
  design surfaces are *not* funicular, so equilibrium needs a visible change of shape.

Shell example graphs (issue 6: "mean vertex movement under 2 % of the mean edge length for meshes from
the optimized pipeline"): graphs/demo.json (= shell_square), shell_freeform, shell_handle and
shell_rect_two_edges run up to Planarize (sizing, FEM, USD dropped; the engine's cache), Planarize's
``mean_movement_rel`` reported in three variants: ``graph`` = the Planarize parameters as the graphs set
them (the headline: first row and the faces around the singular vertices triangulated, distance on the
vertices only with the proximal step; docs/planarize.md "Mesh movement"); ``node defaults`` =
those five parameters removed (quad panels everywhere, the default projection); ``first row split`` = node
defaults + ``split_boundary_cells="supported"``. ``PLANARIZE_BENCH_NO_GRAPHS=1``
skips them.

Planarity (ours and igl's, same metric: distance between the diagonal lines / mean edge length, over
the quads) is printed for both; igl gets only the quads (V compacted, as the guide warns), 100
iterations, threshold 1e-6. The equilibrium residual is recomputed by ``nodes.planarize_check`` (sum of
N_e u_e + load at each free vertex) and divided by the total load. Hausdorff distance (pymeshlab) to
the design surface (grid cases: the unperturbed grid) over the span. Times: the 2025-quad case is
run twice and the faster run is reported (the machine is shared); igl once.
"""
from __future__ import annotations

import json
import os
import time

import igl
import numpy as np

from nodes import planarize_check as chk
from nodes.planarize import PlanarizeOptions, planarize
from nodes.planarize.synthetic import barrel_case, dome_case, grid_mesh
from nodes.planarize.topology import fan_triangulate, poly_topology


def igl_planarize(V, fv, fo):
    deg = np.diff(fo)
    q = np.flatnonzero(deg == 4)
    Q = fv[fo[q][:, None] + np.arange(4)]
    used = np.unique(Q)
    remap = np.full(len(V), -1, np.int64)
    remap[used] = np.arange(len(used))
    Vc = np.ascontiguousarray(V[used], dtype=np.float64)
    Qc = np.ascontiguousarray(remap[Q], dtype=np.int64)
    t = time.perf_counter()
    Vo = igl.planarize_quad_mesh(Vc, Qc, 100, 1e-6)
    dt = time.perf_counter() - t
    pl = chk.face_planarity(Vo, Qc.ravel(), np.arange(0, 4 * len(Qc) + 1, 4))
    return pl, dt


def grid_case(name, maker, nx, bump):
    V, fv, fo, bnd, vs, B = maker(nx=nx, bump=bump)
    kind = "barrel" if maker is barrel_case else "dome"
    Vd = grid_mesh(nx, nx, kind=kind)[0]
    top = poly_topology(fv, fo, len(V))
    return {"name": name, "V": V, "fv": fv, "fo": fo, "bnd": bnd, "vs": vs, "B": B,
            "design": (Vd, fan_triangulate(top)), "corner": None}


def pipeline_case(name, height, edge_length=0.09, nv=6000):
    from nodegraph.testing import run_node
    from nodes.quad.node import CrossField, QuadExtract
    from nodes.quad.synthetic import make_case

    field, B, _ = make_case("curvature", height, target_vertices=nv, support="free_z")
    cr, _ = run_node(CrossField, inputs={"field": field})
    qm, _ = run_node(QuadExtract, inputs={"cross": cr["cross"], "boundary": B}, params={"edge_length": edge_length})
    m = qm["mesh"]
    return {"name": name, "V": m["V"], "fv": m["face_vertices"], "fo": m["face_offsets"], "bnd": m["boundary_vertex"],
            "vs": m["vertex_support"], "B": B, "design": (field["V"], field["F"]),
            "corner": m.get("polygon_corner")}


def run(case, load_model="direct", repeats=1):
    V, fv, fo = case["V"], case["fv"], case["fo"]
    B = case["B"]
    deg = np.diff(fo)
    quad = deg == 4
    pl_in = chk.face_planarity(V, fv, fo)[quad]
    pl_igl, t_igl = igl_planarize(V, fv, fo)
    t_ours = np.inf
    for _ in range(repeats):  # the machine is shared: report the fastest of `repeats` identical runs
        t = time.perf_counter()
        out = planarize(V, fv, fo, boundary_vertex=case["bnd"], vertex_support=case["vs"], polygon=B["polygon"],
                        polygon_z=B["z"], polygon_corner=case["corner"], design_V=case["design"][0],
                        design_F=case["design"][1], opts=PlanarizeOptions(load_model=load_model))
        t_ours = min(t_ours, time.perf_counter() - t)
    # the old projection (GP polish only, damping relative to the last iterate), for the movement column
    out_gp = planarize(V, fv, fo, boundary_vertex=case["bnd"], vertex_support=case["vs"], polygon=B["polygon"],
                       polygon_z=B["z"], polygon_corner=case["corner"], design_V=case["design"][0],
                       design_F=case["design"][1], opts=PlanarizeOptions(load_model=load_model, projection="gp"))
    Vo = out["V"]
    pl = chk.face_planarity(Vo, fv, fo)[quad]
    P = chk.lumped_loads(Vo, fv, fo, out["edges"], 500.0, 165.0)
    R = chk.equilibrium_residuals(Vo, out["edges"], out["axial_force"], P)
    free = ~out["supported"]
    res_rel = float(np.linalg.norm(R, axis=1)[free].max() / np.linalg.norm(P, axis=1).sum())
    top = poly_topology(fv, fo, len(V))
    span = float(B["span"])
    haus = chk.hausdorff_distance(Vo, fan_triangulate(top), *case["design"]) / span
    info = out["info"]
    return {"name": case["name"], "nf": len(deg), "nq": int(quad.sum()), "nv": len(V),
            "pl_in": (pl_in.max(), pl_in.mean()), "igl": (pl_igl.max(), pl_igl.mean(), t_igl),
            "ours": (pl.max(), pl.mean(), t_ours), "res": res_rel, "haus": haus, "move": info["mean_movement_rel"],
                "move_gp": out_gp["info"]["mean_movement_rel"], "it": info["iterations"], "nvar": info["n_variables"]}


GRAPHS = ("demo", "shell_freeform", "shell_handle", "shell_rect_two_edges")


# the Planarize parameters of the graphs' mesh-movement configuration (docs/planarize.md, third round)
MOVEMENT_PARAMS = ("split_boundary_cells", "split_singular_faces", "aux_metric", "nearest_proximal",
                   "nearest_iterations")
VARIANTS = ("graph", "node defaults", "first row split")


def graph_movement(name, variant="graph"):
    """Planarize's metrics on an example graph run up to Planarize; ``variant``: "graph" (its Planarize
    parameters as they are), "node defaults" (MOVEMENT_PARAMS removed), "first row split" (removed, then
    split_boundary_cells = "supported")."""
    import copy

    import nodegraph
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with open(os.path.join(root, "graphs", f"{name}.json")) as fh:
        g = json.load(fh)
    g = copy.deepcopy(g)
    for k in ("sizing", "fem", "usd"):
        g["nodes"].pop(k, None)
    g.pop("summary", None)
    g["outputs"] = {"structure": "planar.structure"}
    pp = g["nodes"]["planar"].setdefault("params", {})
    if variant != "graph":
        for k in MOVEMENT_PARAMS:
            pp.pop(k, None)
    if variant == "first row split":
        pp["split_boundary_cells"] = "supported"
    split = pp.get("split_boundary_cells", "none") + ("+singular" if pp.get("split_singular_faces") else "")
    r = nodegraph.run(g)
    pm, qm = r.report["nodes"]["planar"]["metrics"], r.report["nodes"]["quads"]["metrics"]
    return {"name": name, "variant": variant, "split": split, "move": pm["mean_movement_rel"],
            "plan": pm["planarity_max"],
            "plan_mean": pm["planarity_mean"],
            "res": pm["equilibrium_residual_rel_max"], "haus": pm["hausdorff_rel_span"],
            "members": pm["n_members"], "n_split": pm.get("n_split_faces", 0),
            "collapsed": pm.get("n_collapsed_members", 0),
            "in_plan": (qm.get("planarity_mean"), qm.get("planarity_max")), "mis": qm.get("mean_misalignment_deg"),
            "t": pm.get("time_total_s", pm["time_s"])}


def main():
    cases = [grid_case("barrel 45x45", barrel_case, 45, 0.01), grid_case("dome 30x30", dome_case, 30, 0.0)]
    if not os.environ.get("PLANARIZE_BENCH_GRID_ONLY"):
        cases += [pipeline_case("pipeline dome", "dome"), pipeline_case("pipeline saddle", "saddle")]
    rows = [run(c, repeats=2 if i == 0 else 1) for i, c in enumerate(cases)]
    hdr = (f"{'case':16s} {'faces':>5s} {'quads':>5s} | {'input max/mean %':>17s} | {'igl max/mean %':>17s} "
           f"{'t igl':>6s} | {'ours max/mean %':>17s} {'eq.res/total':>12s} {'Haus/span':>9s} {'move/L':>7s} "
           f"{'gp:':>7s} "
           f"{'iters':>5s} {'t ours':>6s}")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        print(f"{r['name']:16s} {r['nf']:5d} {r['nq']:5d} | {100 * r['pl_in'][0]:8.4f} {100 * r['pl_in'][1]:8.4f} | "
              f"{100 * r['igl'][0]:8.4f} {100 * r['igl'][1]:8.4f} {r['igl'][2]:6.2f} | "
              f"{100 * r['ours'][0]:8.5f} {100 * r['ours'][1]:8.5f} {r['res']:12.2e} {r['haus']:9.2e} "
              f"{r['move']:7.4f} {r['move_gp']:7.4f} {r['it']:5d} {r['ours'][2]:6.2f}")
    print(f"load: {os.getloadavg()[0]:.2f} (1-min average, 2 cores); planarity in %; eq.res = max over free "
          f"vertices of |sum N u + P| / sum |P|; load_model 'direct' (the default); move/L = mean vertex "
          f"movement / mean edge length with projection 'nearest' (default), gp: with projection 'gp'")
    t2000 = next(r["ours"][2] for r in rows if r["name"].startswith("barrel 45"))
    rd = run(cases[0], load_model="auxiliary", repeats=2)
    print(f"barrel 45x45 with load_model='auxiliary' (edge lengths and face areas as variables): "
          f"{rd['ours'][2]:.2f} s, "
          f"{rd['nvar']} variables, planarity max {100 * rd['ours'][0]:.5f} %, eq.res {rd['res']:.2e}")
    grows = []
    if not os.environ.get("PLANARIZE_BENCH_NO_GRAPHS"):
        print("\nshell example graphs: Planarize's mean vertex movement / mean edge length (goal < 0.02)")
        h2 = (f"{'graph':22s} {'variant':>15s} {'split':>18s} {'members':>7s} {'split':>5s} | "
              f"{'input int. quads mean/max %':>27s} "
              f"{'misal.':>6s} | {'move/L':>7s} {'plan max %':>10s} {'eq.res/total':>12s} {'Haus/span':>9s} "
              f"{'coll.':>5s} "
              f"{'t s':>5s}")
        print(h2)
        print("-" * len(h2))
        for name in GRAPHS:
            for variant in VARIANTS:
                r = graph_movement(name, variant)
                grows.append(r)
                print(f"{name:22s} {variant:>15s} {r['split']:>18s} {r['members']:7d} {r['n_split']:5d} | "
                      f"{100 * r['in_plan'][0]:13.3f} "
                      f"{100 * r['in_plan'][1]:13.3f} {r['mis']:6.2f} | {r['move']:7.4f} {100 * r['plan']:10.6f} "
                      f"{r['res']:12.2e} {r['haus']:9.2e} {r['collapsed']:5d} {r['t']:5.2f}")
        print("coll. = members collapsed by the planarization (< 1 % of the mean edge length, from at least that: "
              "gliding support vertices slid onto each other); t s = Planarize's time incl. the robust retries")
    gr = [r for r in grows if r["variant"] == "graph"]
    dflt = [r for r in grows if r["variant"] == "node defaults"]
    spl = [r for r in grows if r["variant"] == "first row split"]
    print(json.dumps({
        "bench": "planarize",
        "planarity_max": float(max([r["ours"][0] for r in rows] + [r["plan"] for r in grows])),
        "planarity_mean": float(max([r["ours"][1] for r in rows] + [r["plan_mean"] for r in grows])),
        "equilibrium_residual_rel_max": float(max([r["res"] for r in rows] + [r["res"] for r in grows])),
        "time_s_2000": float(t2000),
        "mean_movement_rel_max": float(max(r["move"] for r in gr)) if gr else None,
        "mean_movement_rel_node_defaults_max": float(max(r["move"] for r in dflt)) if dflt else None,
        "mean_movement_rel_split_supported_max": float(max(r["move"] for r in spl)) if spl else None,
        "hausdorff_rel_span_graphs_max": float(max(r["haus"] for r in gr)) if gr else None,
    }))


if __name__ == "__main__":
    main()
