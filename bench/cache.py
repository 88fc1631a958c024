"""Cache benchmark: wall time of a cached rerun / a cold run, on a BoundaryInput graph with a fine mesh.

    .venv/bin/python bench/cache.py [--vertices 200000] [--repeats 3]

The cold run computes everything (fresh cache dir). A rerun starts with an empty in-memory cache, so it
hits the *disk* cache: it reads the entries, verifies and loads the output blobs and writes the output
folder again. Also timed: the same through the CLI in fresh processes (interpreter start-up included).
Last line: {"bench": "cache", "ratio": ...}.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import nodegraph
from nodegraph.cache import memory_for


def make_graph(vertices: int) -> dict:
    return {
        "format": "nodegraph", "format_version": 1, "name": "bench_cache",
        "params": {"target_vertices": {"type": "int", "default": vertices}},
        "nodes": {
            "boundary": {"type": "BoundaryInput", "params": {
                "polygon": [[0, 0], [10, 0], [12, 5], [6, 9], [0, 6]], "z": [0.0, 0.5, 1.0, 0.5, 0.0],
                "support": "fixed", "target_vertices": {"param": "target_vertices"}}},
        },
        "outputs": {"boundary": "boundary.boundary", "mesh": "boundary.mesh"},
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vertices", type=int, default=200000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="nodegraph-bench-cache-") as tmp:
        tmp = Path(tmp)
        g = make_graph(args.vertices)
        cache, out = tmp / "cache", tmp / "out"
        t = time.perf_counter()
        r = nodegraph.run(g, cache_dir=cache, out_dir=out)
        cold = time.perf_counter() - t
        assert r.report["nodes"]["boundary"]["cache"] == "miss"
        warm = []
        for _ in range(args.repeats):
            memory_for(cache).clear()
            t = time.perf_counter()
            r = nodegraph.run(g, cache_dir=cache, out_dir=out)
            warm.append(time.perf_counter() - t)
            assert all(n["cache"] == "hit" for n in r.report["nodes"].values())
        warm_s = statistics.median(warm)
        m = r.report["nodes"]["boundary"]["metrics"]
        print(f"graph: BoundaryInput, {m.get('vertices')} vertices, {m.get('faces')} faces")
        print(f"in-process: cold {cold:.3f} s, cached rerun (disk, median of {args.repeats}) {warm_s:.3f} s, "
              f"ratio {warm_s / cold:.4f}")
        # the same through the CLI, fresh processes
        gp = tmp / "g.json"
        gp.write_text(json.dumps(g))
        cli = [sys.executable, "-m", "nodegraph.cli", "run", str(gp), "--out", str(tmp / "cli-out"), "-q",
               "--cache-dir", str(tmp / "cli-cache")]
        t = time.perf_counter()
        subprocess.run(cli, check=True)
        cli_cold = time.perf_counter() - t
        t = time.perf_counter()
        subprocess.run(cli, check=True)
        cli_warm = time.perf_counter() - t
        print(f"CLI (fresh processes, start-up included): cold {cli_cold:.3f} s, cached rerun {cli_warm:.3f} s, "
              f"ratio {cli_warm / cli_cold:.4f}")
        print(json.dumps({"bench": "cache", "ratio": round(warm_s / cold, 4), "cold_s": round(cold, 3),
                          "cached_s": round(warm_s, 3), "cli_ratio": round(cli_warm / cli_cold, 4),
                          "vertices": m.get("vertices")}))


if __name__ == "__main__":
    main()
