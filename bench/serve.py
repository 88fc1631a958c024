"""Hops server benchmark: a cold and a cached solve of a served graph, timed at the client over HTTP.

    .venv/bin/python bench/serve.py [--graph graphs/demo.json] [--repeats 5]

Starts ``nodegraph serve GRAPH`` in a subprocess on a free localhost port with a fresh cache folder,
sends the solve request Grasshopper's Hops component sends (every graph parameter at its default as a
data tree), then: the same request again (``--repeats`` times, median), and a "slider moved and moved
back" pair (the first graph parameter at 1.1 x its default, then the default again; the move back is the
timed one). Checks that the cached answers equal the cold one. Last line:
{"bench": "serve", "cold_s": ..., "cached_s": ..., "slider_back_s": ...}.
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _post(base: str, body: dict, timeout: float = 1800) -> tuple[float, dict]:
    req = urllib.request.Request(base + "/solve", data=json.dumps(body).encode(),
                                 headers={"Content-Type": "application/json"})
    t = time.perf_counter()
    with urllib.request.urlopen(req, timeout=timeout) as r:
        out = json.loads(r.read())
    return time.perf_counter() - t, out


def _request(desc: dict, values: dict) -> dict:
    types = {"Number": "System.Double", "Integer": "System.Int32", "Boolean": "System.Boolean", "Text": "System.String"}
    vals = []
    for p in desc["Inputs"]:
        v = values.get(p["Name"])
        tree = {} if v is None else {"{0}": [{"type": types[p["ParamType"]], "data": json.dumps(v)}]}
        vals.append({"ParamName": p["Name"], "InnerTree": tree})
    return {"pointer": desc["Uri"], "values": vals, "modelunits": "Meters", "absolutetolerance": 0.001}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--graph", default=str(ROOT / "graphs" / "demo.json"))
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="nodegraph-bench-serve-") as tmp:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        env = dict(os.environ, NODEGRAPH_CACHE_DIR=str(Path(tmp) / "cache"))
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p])
        log = open(Path(tmp) / "serve.log", "w")
        proc = subprocess.Popen([sys.executable, "-m", "nodegraph", "serve", args.graph, "--port", str(port)],
                                env=env, stdout=log, stderr=subprocess.STDOUT)
        base = f"http://127.0.0.1:{port}"
        try:
            for _ in range(200):
                try:
                    comps = json.loads(urllib.request.urlopen(base + "/", timeout=5).read())
                    break
                except OSError:
                    if proc.poll() is not None:
                        raise SystemExit("server exited:\n" + (Path(tmp) / "serve.log").read_text()) from None
                    time.sleep(0.3)
            desc = comps[0]
            defaults = {p["Name"]: p.get("Default") for p in desc["Inputs"]}
            body = _request(desc, defaults)
            cold, first = _post(base, body)
            if first.get("errors"):
                raise SystemExit(f"solve failed: {first['errors']}")
            cached = []
            for _ in range(args.repeats):
                t, again = _post(base, body)
                assert again == first, "a cached solve answered differently"
                cached.append(t)
            slider = next((p["Name"] for p in desc["Inputs"] if p["ParamType"] == "Number"
                           and isinstance(p.get("Default"), (int, float)) and p["Default"]), None)
            back = None
            if slider is not None:
                moved = dict(defaults, **{slider: 1.1 * defaults[slider]})
                t_moved, _ = _post(base, _request(desc, moved))
                back, again = _post(base, body)
                assert again == first
            out = {p["ParamName"]: sum(len(b) for b in p["InnerTree"].values()) for p in first["values"]}
        finally:
            proc.terminate()
            proc.wait(timeout=30)
            log.close()
    print(f"graph: {args.graph} served as {desc['Uri']}; outputs (items): {out}")
    print(f"cold solve (fresh cache, HTTP round trip): {cold:.2f} s")
    print(f"cached solve, median of {args.repeats}: {statistics.median(cached):.3f} s "
          f"(min {min(cached):.3f}, max {max(cached):.3f})")
    if back is not None:
        print(f"slider {slider} moved to 1.1 x default: {t_moved:.2f} s; moved back: {back:.3f} s")
    print(json.dumps({"bench": "serve", "cold_s": round(cold, 3), "cached_s": round(statistics.median(cached), 4),
                      "slider_back_s": None if back is None else round(back, 4)}))


if __name__ == "__main__":
    main()
