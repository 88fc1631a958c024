"""Sweep benchmark: a 16-variant sweep with the serial, process-pool and Dask LocalCluster executors.

    .venv/bin/python bench/sweep.py [--vertices 40000] [--workers 2]

Graph: BoundaryInput (a fine mesh, the same in every variant, so it is computed once) -> toy.Smooth
(Laplacian smoothing, real CPU work; 4 iteration counts x 4 weights = 16 variants). Every executor starts
from an empty cache directory; the Dask time includes starting the LocalCluster (processes, 1 thread
each). Each executor runs --repeats times (default 2), the minimum wall time is reported: the machine is
shared, timings are noisy. Last line: {"bench": "sweep", "serial_s", "pool_s", "dask_s", "shared_evaluations"}.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from nodegraph.registry import Registry
from nodegraph.sweep import sweep


def make_graph(vertices: int) -> dict:
    return {
        "format": "nodegraph", "format_version": 1, "name": "bench_sweep",
        "nodes": {
            "boundary": {"type": "BoundaryInput", "params": {
                "polygon": [[0, 0], [10, 0], [12, 5], [6, 9], [0, 6]], "target_vertices": vertices}},
            "smooth": {"type": "toy.Smooth", "params": {"iterations": 100, "weight": 0.5},
                       "inputs": {"mesh": {"from": "boundary.mesh"}}},
        },
        "outputs": {"z": "smooth.z"},
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vertices", type=int, default=40000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2, help="runs per executor (fresh cache each); the minimum is kept")
    args = ap.parse_args()
    reg = Registry()  # the catalogue (entry points) ...
    reg.load_module("nodegraph.toys")  # ... plus the toy node doing the per-variant work
    g = make_graph(args.vertices)
    grid = {"smooth.iterations": [150, 300, 450, 600], "smooth.weight": [0.2, 0.4, 0.6, 0.8]}
    times, tables, shared = {}, {}, None
    with tempfile.TemporaryDirectory(prefix="nodegraph-bench-sweep-") as tmp:
        for rep in range(args.repeats):
            for ex in ("serial", "pool", "dask"):
                t = time.perf_counter()
                r = sweep(g, grid, executor=ex, workers=args.workers, registry=reg,
                          cache_dir=Path(tmp) / f"cache-{ex}-{rep}", out_dir=Path(tmp) / f"out-{ex}-{rep}",
                          dask_processes=True)
                dt = time.perf_counter() - t
                times[ex] = min(times.get(ex, dt), dt)
                tables[ex] = r.table_csv()
                assert all(v.status == "ok" for v in r.variants), [v.error for v in r.variants]
                shared = r.shared_evaluations
                print(f"{ex:>6}: {dt:7.2f} s  ({len(r.variants)} variants, {r.evaluations} node evaluations, "
                      f"{r.tasks} computed, {r.shared_evaluations} shared)")
    print(f"tables identical across executors: {len(set(tables.values())) == 1}")
    print(json.dumps({"bench": "sweep", "serial_s": round(times["serial"], 3), "pool_s": round(times["pool"], 3),
                      "dask_s": round(times["dask"], 3), "shared_evaluations": shared}))


if __name__ == "__main__":
    main()
