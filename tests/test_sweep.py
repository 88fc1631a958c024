"""Sweeps: every executor gives the identical table; shared upstream work runs once; failures are rows."""
import csv
import io
import json
import subprocess
import sys

import pytest

from nodegraph.sweep import Range, make_variants, parse_grid_values, sweep

GRAPH = {
    "format": "nodegraph", "format_version": 1, "name": "sw",
    "params": {"k": {"type": "float", "default": 3.0}},
    "nodes": {
        "src": {"type": "toy.Source", "params": {"n": 40}},
        "sc": {"type": "toy.Scale", "params": {"factor": {"param": "k"}}, "inputs": {"x": {"from": "src.values"}}},
        "sum": {"type": "toy.Sum", "inputs": {"x": {"from": "sc.y"}}},
        "chk": {"type": "toy.Fail", "params": {"how": "none"}, "inputs": {"x": {"from": "sc.y"}}},
    },
    "outputs": {"total": "sum.total", "checked": "chk.y"},
}
GRID = {"k": [1.0, 2.0], "sum.mode": ["sum", "mean"], "chk.how": ["none", "node_error"]}


def test_all_executors_give_identical_tables(tmp_path, toy_registry):
    tables = {}
    for ex in ("serial", "pool", "dask"):
        r = sweep(GRAPH, GRID, executor=ex, workers=2, registry=toy_registry, cache_dir=tmp_path / f"c-{ex}",
                  out_dir=tmp_path / f"o-{ex}", dask_processes=False)
        tables[ex] = r.table_csv()
        # 8 variants x 4 nodes = 32 evaluations; distinct: src 1, sc 2, sum 4, chk 4 = 11
        assert (r.evaluations, r.tasks, r.shared_evaluations, r.hits) == (32, 11, 21, 0)
        assert (tmp_path / f"o-{ex}" / "table.csv").read_text() == tables[ex]
    assert tables["serial"] == tables["pool"] == tables["dask"]
    rows = list(csv.DictReader(io.StringIO(tables["serial"])))
    assert len(rows) == 8
    failed = [r for r in rows if r["status"] == "failed"]
    assert len(failed) == 4 and all(r["chk.how"] == "node_error" for r in failed)
    assert all("node 'chk'" in r["error"] and "/nodes/chk/params/how" in r["error"] for r in failed)
    ok = {(r["k"], r["sum.mode"]): float(r["sum.total"]) for r in rows if r["status"] == "ok"}
    assert ok == {("1.0", "sum"): 780.0, ("1.0", "mean"): 19.5, ("2.0", "sum"): 1560.0, ("2.0", "mean"): 39.0}
    # the variants' outputs are written too
    v0 = json.loads((tmp_path / "o-pool" / "variants" / "000" / "variant.json").read_text())
    total = json.loads((tmp_path / "o-pool" / "variants" / "000" / "total.json").read_text())
    assert v0["status"] == "ok" and total == 780.0


def test_rerun_hits_the_shared_cache(tmp_path, toy_registry):
    kw = dict(executor="serial", registry=toy_registry, cache_dir=tmp_path / "c")
    sweep(GRAPH, {"k": [1.0, 2.0]}, **kw)
    r = sweep(GRAPH, {"k": [1.0, 2.0, 4.0]}, **kw)
    assert r.tasks == 1 + 3 + 3 + 3 and r.hits == 1 + 2 + 2 + 2


def test_invalid_variant_is_a_row(tmp_path, toy_registry):
    r = sweep(GRAPH, {"src.n": [5, 0]}, executor="serial", registry=toy_registry, cache_dir=tmp_path / "c")
    assert [v.status for v in r.variants] == ["ok", "invalid"]
    assert "/nodes/src/params/n" in r.rows[1]["error"]


def test_grid_parsing_and_sampling():
    assert parse_grid_values("1,2.5,abc") == [1, 2.5, "abc"]
    assert parse_grid_values("[0,1],[2,3]") == [[0, 1], [2, 3]]
    assert parse_grid_values("0.1:0.5") == Range(0.1, 0.5)
    a = make_variants({"a": [1, 2, 3], "b": Range(0, 10)}, samples=5, seed=7)
    assert a == make_variants({"a": [1, 2, 3], "b": Range(0, 10)}, samples=5, seed=7)
    assert all(v["a"] in (1, 2, 3) and 0 <= v["b"] <= 10 and isinstance(v["b"], int) for v in a)
    assert len(make_variants({"a": [1, 2], "b": ["x", "y", "z"]})) == 6


def test_cli_sweep(tmp_path, cli_env):
    p = tmp_path / "g.json"
    p.write_text(json.dumps(GRAPH))
    r = subprocess.run([sys.executable, "-m", "nodegraph.cli", "sweep", str(p), "--grid", "k=1,2",
                        "--grid", "chk.how=none,node_error", "--executor", "serial", "--metric", "sum.total",
                        "--out", str(tmp_path / "out"), "-q"], env=cli_env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 3, r.stderr  # some variants failed
    rows = list(csv.DictReader(io.StringIO((tmp_path / "out" / "table.csv").read_text())))
    assert [row["status"] for row in rows] == ["ok", "failed", "ok", "failed"]
    assert list(rows[0]) == ["variant", "k", "chk.how", "status", "error", "sum.total"]
    assert "shared" in r.stderr


def test_dask_cancellation_from_the_client(tmp_path, toy_registry):
    import threading

    from nodegraph.errors import Cancelled
    from nodegraph.events import Events

    ev = threading.Event()

    def sink(e):
        if e.kind == "node_finished":
            ev.set()  # cancel as soon as the first task completes

    g = json.loads(json.dumps(GRAPH))
    g["nodes"]["sc"]["params"]["sleep"] = 0.6
    with pytest.raises(Cancelled):
        sweep(g, {"k": [1.0, 2.0, 3.0, 4.0]}, executor="dask", workers=1, registry=toy_registry,
              cache_dir=tmp_path / "c", events=Events(sink), cancel_event=ev, dask_processes=False)
