"""``nodegraph serve``: a graph as a Hops component, solved over HTTP as Grasshopper sends it, against
``nodegraph run`` of the same graph (separate caches, separate processes)."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

rh = pytest.importorskip("rhino3dm")

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT = 120  # s per request; the whole module sends 9 requests


def _tiny_graph() -> dict:
    """graphs/shell_square.json made cheap: a graph parameter for the triangulation size, coarse quads,
    10 optimizer iterations, ExportRhino instead of USD, and a summary."""
    d = json.loads((ROOT / "graphs" / "shell_square.json").read_text())
    d["name"] = "tiny_shell"
    d["params"]["target_vertices"] = {"type": "int", "default": 300, "min": 30, "max": 5000, "unit": "1",
                                      "doc": "approximate vertex count of the triangulation"}
    d["params"]["edge_length"]["default"] = 2.5
    d["nodes"]["boundary"]["params"]["target_vertices"] = {"param": "target_vertices"}
    d["nodes"]["opt"]["params"]["max_iterations"] = 10
    usd = d["nodes"].pop("usd")
    d["nodes"]["rhino"] = {"type": "ExportRhino", "inputs": usd["inputs"], "params": {"filename": "tiny.3dm"}}
    d["outputs"].pop("scene")
    d["outputs"]["model"] = "rhino.model"
    d["summary"] = {"steel mass (kg)": "sizing.total_mass_kg", "max utilization": "fem.max_utilization",
                    "members": "planar.n_members"}
    return d


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(cache: Path) -> dict:
    env = dict(os.environ, NODEGRAPH_CACHE_DIR=str(cache))
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p])
    return env


def _nodegraph(*args) -> list[str]:
    return [sys.executable, "-m", "nodegraph", *args]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    d = tmp_path_factory.mktemp("hops")
    graph = d / "tiny.json"
    graph.write_text(json.dumps(_tiny_graph(), indent=1))
    port = _free_port()
    log = open(d / "serve.log", "w")
    proc = subprocess.Popen(_nodegraph("serve", str(graph), "--port", str(port)), cwd=d, env=_env(d / "cache-serve"),
                            stdout=log, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            urllib.request.urlopen(base + "/", timeout=5).read()
            break
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                raise RuntimeError("nodegraph serve did not start:\n" + (d / "serve.log").read_text()) from None
            time.sleep(0.3)
    yield {"base": base, "dir": d, "graph": graph, "log": d / "serve.log", "proc": proc}
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
    log.close()


def _get(base, path):
    with urllib.request.urlopen(base + path, timeout=TIMEOUT) as r:
        return r.status, json.loads(r.read())


def _post(base, body, path="/solve"):
    data = body if isinstance(body, bytes) else json.dumps(body).encode()
    req = urllib.request.Request(base + path, data=data, headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=TIMEOUT) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def _item(t, d):
    return {"type": t, "data": d}


def _request(values: dict, curve=None) -> dict:
    """A solve request as Grasshopper's Hops component sends it: every input, as a data tree."""
    types = {float: "System.Double", int: "System.Int32"}
    vals = [{"ParamName": k, "InnerTree": {"{0}": [_item(types[type(v)], json.dumps(v))]} if v is not None else {}}
            for k, v in values.items()]
    vals.append({"ParamName": "boundary", "InnerTree": {} if curve is None else {
        "{0}": [_item("Rhino.Geometry.PolylineCurve", json.dumps(curve.Encode()))]}})
    return {"absolutetolerance": 0.001, "angletolerance": 1.0, "modelunits": "Meters", "algo": None,
            "pointer": "/tiny_shell", "cachesolve": False, "recursionlevel": 0, "values": vals,
            "warnings": [], "errors": []}


def _outputs(body) -> dict:
    out = {}
    for v in body["values"]:
        items = [i for branch in v["InnerTree"].values() for i in branch]
        out[v["ParamName"]] = items
    return out


def _lines(items) -> np.ndarray:
    L = [json.loads(i["data"]) for i in items]
    assert all(i["type"] == "Rhino.Geometry.Line" for i in items)
    return np.array([[[p["From"]["X"], p["From"]["Y"], p["From"]["Z"]], [p["To"]["X"], p["To"]["Y"], p["To"]["Z"]]]
                     for p in L])


def _run(server, name, *sets):
    out = server["dir"] / name
    cmd = _nodegraph("run", str(server["graph"]), "--out", str(out), "-q", "--3dm", str(out / "copy.3dm"))
    for s in sets:
        cmd += ["--set", s]
    subprocess.run(cmd, cwd=server["dir"], env=_env(server["dir"] / "cache-run"), check=True, timeout=300,
                   capture_output=True)
    rep = json.loads((out / "report.json").read_text())
    st = np.load(out / "structure.npz")
    return rep, {k: st[k] for k in st.files}, out


def _check_against_run(body, rep, st):
    out = _outputs(body)
    ends = _lines(out["members"])
    assert np.allclose(ends, st["V"][st["edges"]], rtol=0, atol=1e-12)
    assert np.allclose([float(i["data"]) for i in out["axial_force_kN"]], st["axial_force"] / 1e3, rtol=1e-12)
    fo = st["face_offsets"]
    assert len(out["panels"]) == len(fo) - 1
    for f in (0, len(fo) - 2):
        mesh = rh.CommonObject.Decode(json.loads(out["panels"][f]["data"]))
        P = np.array([[p.X, p.Y, p.Z] for p in mesh.Vertices.ToPoint3dArray()])
        assert np.allclose(P, st["V"][st["face_vertices"][fo[f]:fo[f + 1]]], rtol=0, atol=1e-12)
    for label, value in rep["summary"].items():
        name = label if label != "members" else "members (summary)"
        served = float(out[name][0]["data"])
        if value is None:  # report.json writes a non-finite figure as null (a failed design: utilization inf)
            assert not np.isfinite(served)
        else:
            assert served == pytest.approx(value, rel=1e-12)


def test_description_lists_inputs_with_units_and_bounds(server):
    status, comps = _get(server["base"], "/")
    assert status == 200 and [c["Uri"] for c in comps] == ["/tiny_shell"]
    status, d = _get(server["base"], "/tiny_shell")
    assert status == 200
    ins = {p["Name"]: p for p in d["Inputs"]}
    assert set(ins) == {"edge_length", "member_weight", "target_vertices", "boundary"}
    assert ins["edge_length"]["ParamType"] == "Number" and "unit m" in ins["edge_length"]["Description"]
    assert "range [0.2, inf]" in ins["edge_length"]["Description"] and ins["edge_length"]["Default"] == 2.5
    assert ins["target_vertices"]["ParamType"] == "Integer" and "range [30, 5000]" in ins["target_vertices"][
        "Description"]
    assert ins["boundary"]["ParamType"] == "Curve"
    outs = [p["Name"] for p in d["Outputs"]]
    assert outs == ["members", "panels", "axial_force_kN", "steel mass (kg)", "max utilization", "members (summary)"]
    assert "localhost only" in server["log"].read_text()


def test_solve_matches_nodegraph_run_and_repeats_from_the_cache(server):
    body = _request({"edge_length": 2.5, "member_weight": None, "target_vertices": 300})
    status, first = _post(server["base"], body)
    assert status == 200, first
    rep, st, out = _run(server, "run_default")
    _check_against_run(first, rep, st)
    status, again = _post(server["base"], body)
    assert status == 200 and again == first
    assert "(7 of 7 nodes from the cache)" in server["log"].read_text()
    # nodegraph run --3dm: the copy carries the run's graph hash and one line per member
    model = rh.File3dm.Read(str(out / "copy.3dm"))
    assert model.Strings["graph_hash"] == rep["graph_hash"]
    lines = [o for o in model.Objects if isinstance(o.Geometry, rh.LineCurve)
             and str(model.Layers[o.Attributes.LayerIndex].FullPath).startswith("Members::")]
    assert len(lines) == len(st["edges"])


def test_boundary_curve_and_params_as_grasshopper_sends_them(server):
    pts = [[0.0, 0.0, 0.0], [16.0, 0.0, 0.0], [16.0, 12.0, 1.0], [0.0, 12.0, 1.0]]
    curve = rh.PolylineCurve([rh.Point3d(*p) for p in pts + pts[:1]])
    body = _request({"edge_length": 4.0, "member_weight": 20.0, "target_vertices": 100}, curve)
    status, got = _post(server["base"], body)
    assert status == 200, got
    rep, st, _ = _run(server, "run_curve", "edge_length=4.0", "member_weight=20.0", "target_vertices=100",
                      f"boundary.polygon={json.dumps([p[:2] for p in pts])}",
                      f"boundary.z={json.dumps([p[2] for p in pts])}")
    _check_against_run(got, rep, st)
    assert st["V"][:, 0].max() == pytest.approx(16.0) and st["V"][:, 1].max() == pytest.approx(12.0)


def test_bad_inputs_give_error_messages_and_the_server_keeps_serving(server):
    base = server["base"]
    status, r = _post(base, _request({"edge_length": 0.01, "member_weight": None, "target_vertices": 300}))
    assert status == 500 and r["values"] == [] and "edge_length" in r["errors"][0] and ">= 0.2" in r["errors"][0]
    assert "Traceback" not in r["errors"][0]
    open_curve = rh.PolylineCurve([rh.Point3d(0, 0, 0), rh.Point3d(5, 0, 0), rh.Point3d(5, 5, 0)])
    status, r = _post(base, _request({"edge_length": 2.5, "member_weight": None, "target_vertices": 300},
                                     open_curve))
    assert status == 500 and "closed polyline" in r["errors"][0]
    status, r = _post(base, b"{not json")
    assert status == 500 and "not JSON" in r["errors"][0]
    assert server["proc"].poll() is None
    status, r = _post(base, _request({"edge_length": 2.5, "member_weight": None, "target_vertices": 300}))
    assert status == 200 and len(_outputs(r)["members"]) > 0
