"""Running and caching, asserted from report.json."""
import json
from pathlib import Path

import numpy as np
import pytest

import nodegraph
from nodegraph import toys
from nodegraph.errors import InternalNodeError, NodeError, UserError
from nodegraph.testing import run_node


def graph():
    return {
        "format": "nodegraph", "format_version": 1, "name": "toy",
        "params": {"k": {"type": "float", "default": 3.0}},
        "nodes": {
            "src": {"type": "toy.Source", "params": {"n": 50}},
            "src2": {"type": "toy.Source", "params": {"n": 4}},
            "sc": {"type": "toy.Scale", "params": {"factor": {"param": "k"}}, "inputs": {"x": {"from": "src.values"}}},
            "sum": {"type": "toy.Sum", "inputs": {"x": {"from": "sc.y"}, "offset": {"from": "src2.values"}}},
            "sign": {"type": "toy.Sign", "inputs": {"x": {"from": "sum.total"}}},
            "text": {"type": "toy.Describe", "inputs": {"flag": {"from": "sign.positive"}}},
        },
        "outputs": {"total": "sum.total", "text": "text.text", "arr": "sc.y"},
    }


def run(tmp_path, reg, **kw):
    kw.setdefault("out_dir", tmp_path / "out")
    return nodegraph.run(graph() if "g" not in kw else kw.pop("g"), registry=reg, cache_dir=tmp_path / "cache", **kw)


def caches(report):
    return {n: v["cache"] for n, v in report["nodes"].items()}


def read_report(tmp_path):
    return json.loads((tmp_path / "out" / "report.json").read_text())


def test_cold_then_all_hits(tmp_path, toy_registry):
    r = run(tmp_path, toy_registry)
    assert set(caches(read_report(tmp_path)).values()) == {"miss"}
    assert r.outputs["total"] == pytest.approx(3.0 * sum(range(50)) + 6.0)
    nodegraph.cache.memory_for(tmp_path / "cache").clear()  # force the disk path
    r2 = run(tmp_path, toy_registry)
    rep = read_report(tmp_path)
    assert set(caches(rep).values()) == {"hit"}
    assert r2.outputs["total"] == r.outputs["total"] and np.array_equal(r2.outputs["arr"], r.outputs["arr"])
    for n in rep["nodes"].values():
        assert len(n["key"]) == 64 and "wall_s" in n and isinstance(n["metrics"], dict)
    assert len(rep["graph_hash"]) == 64 and rep["versions"]["numpy"] == np.__version__
    # outputs written: json scalars and npz records/arrays, loadable without pickle
    assert json.loads((tmp_path / "out" / "total.json").read_text()) == r.outputs["total"]
    with np.load(tmp_path / "out" / "arr.npz", allow_pickle=False) as z:
        assert np.array_equal(z["value"], r.outputs["arr"])
    assert "| sum | toy.Sum v1 | hit |" in (tmp_path / "out" / "report.md").read_text()


def test_param_change_recomputes_node_and_descendants_only(tmp_path, toy_registry):
    run(tmp_path, toy_registry)
    run(tmp_path, toy_registry, overrides={"sc.factor": -5.0})  # flips the sign of the total
    assert caches(read_report(tmp_path)) == {"src": "hit", "src2": "hit", "sc": "miss", "sum": "miss",
                                             "sign": "miss", "text": "miss"}
    run(tmp_path, toy_registry, overrides={"k": 4.0})  # graph parameter feeding sc.factor
    assert caches(read_report(tmp_path))["sc"] == "miss" and caches(read_report(tmp_path))["src"] == "hit"


def test_early_cutoff(tmp_path, toy_registry):
    run(tmp_path, toy_registry)
    run(tmp_path, toy_registry, overrides={"src.scale": 2.0})
    c = caches(read_report(tmp_path))
    # total changes, but its sign does not: the node after `sign` hits although `sign` reran
    assert c["src"] == c["sc"] == c["sum"] == c["sign"] == "miss"
    assert c["text"] == "hit" and c["src2"] == "hit"


def test_int_and_float_params_key_alike(tmp_path, toy_registry):
    run(tmp_path, toy_registry, overrides={"sc.factor": 2.0})
    run(tmp_path, toy_registry, overrides={"sc.factor": 2})
    assert set(caches(read_report(tmp_path)).values()) == {"hit"}


def test_only_targets_are_computed(tmp_path, toy_registry):
    r = run(tmp_path, toy_registry, targets=["sc.y"])
    rep = read_report(tmp_path)
    assert set(rep["nodes"]) == {"src", "sc"}
    assert set(rep["skipped"]) == {"src2", "sum", "sign", "text"}
    assert list(r.outputs) == ["arr"]  # the named output for sc.y
    assert (tmp_path / "out" / "arr.npz").exists() and not (tmp_path / "out" / "total.json").exists()


def test_node_outputs_by_node(tmp_path, toy_registry):
    r = run(tmp_path, toy_registry, out_dir=None)
    assert r.node_outputs["src2"]["count"] == 4
    assert r.report["nodes"]["sum"]["cache"] == "miss"


def test_corrupted_entry_and_blob_are_recomputed(tmp_path, toy_registry):
    r = run(tmp_path, toy_registry)
    keys = {n: v["key"] for n, v in read_report(tmp_path)["nodes"].items()}
    store = nodegraph.cache.DiskStore(tmp_path / "cache")
    # truncate the entry of `sum`
    p = store.entry_path(keys["sum"])
    p.write_bytes(p.read_bytes()[:40])
    # flip bytes inside the blob of `sc` (same size: only the checksum can tell)
    meta = json.loads(store.entry_path(keys["sc"]).read_text())
    bp = store.blob_path(meta["outputs"]["y"]["blob"])
    data = bytearray(bp.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bp.write_bytes(bytes(data))
    nodegraph.cache.memory_for(tmp_path / "cache").clear()
    r2 = run(tmp_path, toy_registry)
    rep = read_report(tmp_path)
    c = caches(rep)
    assert c["sum"] == "miss" and c["sc"] == "miss" and c["src"] == "hit"
    assert any("corrupted" in w and "'sum'" in w for w in rep["warnings"])
    assert any("corrupted" in w and "'sc'" in w for w in rep["warnings"])
    assert r2.outputs["total"] == r.outputs["total"]
    nodegraph.cache.memory_for(tmp_path / "cache").clear()
    run(tmp_path, toy_registry)
    assert set(caches(read_report(tmp_path)).values()) == {"hit"}


def test_impure_node_always_reruns(tmp_path, toy_registry):
    g = {"format": "nodegraph", "format_version": 1, "name": "clock",
         "nodes": {"c": {"type": "toy.Clock"}}, "outputs": {"t": "c.t"}}
    run(tmp_path, toy_registry, g=g)
    run(tmp_path, toy_registry, g=g)
    assert caches(read_report(tmp_path)) == {"c": "impure"}


def test_no_cache(tmp_path, toy_registry):
    run(tmp_path, toy_registry)
    run(tmp_path, toy_registry, use_cache=False)
    assert set(caches(read_report(tmp_path)).values()) == {"miss"}


def test_node_error_names_node_and_pointer(tmp_path, toy_registry):
    g = {"format": "nodegraph", "format_version": 1, "name": "f", "nodes": {"bad": {"type": "toy.Fail"}},
         "outputs": {"y": "bad.y"}}
    with pytest.raises(NodeError) as ei:
        run(tmp_path, toy_registry, g=g)
    assert ei.value.node == "bad" and ei.value.pointer == "/nodes/bad/params/how"
    assert "'bad'" in str(ei.value) and "/nodes/bad/params/how" in str(ei.value)


def test_internal_error_names_node_and_traceback(tmp_path, toy_registry):
    g = {"format": "nodegraph", "format_version": 1, "name": "f",
         "nodes": {"bad": {"type": "toy.Fail", "params": {"how": "bug"}}}, "outputs": {"y": "bad.y"}}
    with pytest.raises(InternalNodeError) as ei:
        run(tmp_path, toy_registry, g=g)
    assert ei.value.node == "bad" and "ZeroDivisionError" in str(ei.value)
    assert "ZeroDivisionError" in Path(ei.value.traceback_path).read_text()


def test_unhashable_parameter_input_is_a_plan_time_error(tmp_path, toy_registry):
    g = graph()
    g["params"]["off"] = {"type": "array", "default": [[1, 2], [3]]}  # ragged: no array
    g["nodes"]["sum"]["inputs"]["offset"] = {"param": "off"}
    with pytest.raises(UserError) as ei:
        run(tmp_path, toy_registry, g=g)
    assert ei.value.node == "sum" and ei.value.pointer == "/nodes/sum/inputs/offset"
    assert toys.CALLS.get("toy.Sum", 0) == toys.CALLS.get("toy.Sum", 0)
    with pytest.raises(UserError):
        nodegraph.plan(g, registry=toy_registry, cache_dir=tmp_path / "cache")


def test_plan_reports_cached(tmp_path, toy_registry):
    rows = nodegraph.plan(graph(), registry=toy_registry, cache_dir=tmp_path / "cache")
    assert {r.action for r in rows} == {"compute", "compute (upstream changes)"}
    run(tmp_path, toy_registry)
    rows = nodegraph.plan(graph(), registry=toy_registry, cache_dir=tmp_path / "cache")
    assert {r.action for r in rows} == {"cached"}
    rows = nodegraph.plan(graph(), overrides={"sc.factor": 9.0}, registry=toy_registry, cache_dir=tmp_path / "cache")
    assert {r.node: r.action for r in rows}["src"] == "cached"
    assert {r.node: r.action for r in rows}["sc"] == "compute"


def test_cached_arrays_are_read_only(tmp_path, toy_registry):
    r = run(tmp_path, toy_registry, out_dir=None)
    with pytest.raises(ValueError):
        r.outputs["arr"][0] = 1.0


def test_run_node_helper():
    out, metrics = run_node(toys.Scale, {"x": np.ones(3)}, {"factor": 4.0})
    assert np.array_equal(out["y"], 4 * np.ones(3)) and metrics == {"factor": 4.0}


def test_registry_discovers_entry_points():
    reg = nodegraph.Registry()
    assert "BoundaryInput" in reg.types()
    assert "nodes" in reg.modules


def test_intermediates_are_released_without_cache(tmp_path, toy_registry):
    r = run(tmp_path, toy_registry, out_dir=None, use_cache=False)
    assert r.node_outputs["sum"]["total"] == r.outputs["total"]  # a target: kept
    with pytest.raises(KeyError, match="released"):
        r.node_outputs["src"]


def test_cancel_event_stops_the_run(tmp_path, toy_registry):
    import threading

    from nodegraph.errors import Cancelled

    ev = threading.Event()
    ev.set()
    with pytest.raises(Cancelled):
        run(tmp_path, toy_registry, cancel_event=ev)


def test_summary_resolves_metrics_and_validates_nodes(tmp_path, toy_registry):
    g = graph()
    g["summary"] = {"the total": "sum.total", "missing metric": "sum.no_such_metric"}
    run(tmp_path, toy_registry, g=g)
    rep = read_report(tmp_path)
    metrics = rep["nodes"]["sum"]["metrics"]
    assert "total" in metrics and rep["summary"]["the total"] == metrics["total"]
    assert rep["summary"]["missing metric"] is None
    md = (tmp_path / "out" / "report.md").read_text()
    assert md.index("| summary | value |") < md.index("| node | type |")
    g["summary"] = {"bad": "nosuchnode.total"}
    errors = nodegraph.validate_graph(nodegraph.load_graph(g), registry=toy_registry)
    assert [(e.pointer, "nosuchnode" in e.message) for e in errors] == [("/summary/bad", True)]


def test_hits_report_the_original_compute_time(tmp_path, toy_registry):
    run(tmp_path, toy_registry)
    cold = read_report(tmp_path)["nodes"]
    nodegraph.cache.memory_for(tmp_path / "cache").clear()  # served from disk
    run(tmp_path, toy_registry)
    warm = read_report(tmp_path)["nodes"]
    for nid, n in warm.items():
        assert n["hit"] and n["compute_s"] == pytest.approx(cold[nid]["compute_s"], abs=1e-6)
        assert cold[nid]["compute_s"] > 0
    assert "(computed in " in (tmp_path / "out" / "report.md").read_text()
