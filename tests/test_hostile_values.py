"""What a node returns is checked against what the store can encode, and non-finite results fail the node."""
import json

import numpy as np
import pytest

import nodegraph
from nodegraph.cache import memory_for
from nodegraph.errors import InternalNodeError, NodeError
from nodegraph.node import Node, Output, Param
from nodegraph.types import get_type, register_record

register_record("test.Rec", "a record for these tests", {"x": "optional: anything"})


class MakeRec(Node):
    type_id = "test.MakeRec"
    outputs = {"rec": Output("test.Rec"), "j": Output("json")}
    params = {"kind": Param("str", default="nested")}

    def run(self, ctx, kind):
        if kind == "nested":
            rec = {"loops": [np.arange(3), np.array([1.5, 2.5])], "pair": (1, "a"), "d": {"m": np.eye(2)},
                   "n": np.int64(7), "plain": np.arange(4.0)}
            return {"rec": rec, "j": {"t": (1, 2), "a": np.arange(2)}}, {}
        if kind == "set":
            return {"rec": {"s": {1, 2}}, "j": 0}, {}
        if kind == "intkeys":
            return {"rec": {"d": {1: 2}}, "j": 0}, {}
        if kind == "nan_array":
            return {"rec": {"phi": np.array([1.0, np.inf, np.nan])}, "j": 0}, {}
        if kind == "nan_json":
            return {"rec": {"a": np.zeros(2)}, "j": {"r": [1.0, float("nan")]}}, {}
        raise AssertionError(kind)


class NaNMetric(Node):
    type_id = "test.NaNMetric"
    outputs = {"v": Output("float")}
    allow_nonfinite = ()

    def run(self, ctx):
        return {"v": 1.0}, {"ratio": float("nan"), "big": float("inf")}


class AllowedInf(Node):
    type_id = "test.AllowedInf"
    outputs = {"rec": Output("test.Rec")}
    allow_nonfinite = ("rec.utilization",)

    def run(self, ctx):
        return {"rec": {"utilization": np.array([0.5, np.inf])}}, {}


@pytest.fixture
def reg():
    r = nodegraph.Registry(discover=False)
    for c in (MakeRec, NaNMetric, AllowedInf):
        r.register(c)
    return r


def g(kind="nested", node="test.MakeRec"):
    params = {"kind": kind} if node == "test.MakeRec" else {}
    port = "rec" if node != "test.NaNMetric" else "v"
    return {"format": "nodegraph", "format_version": 1, "name": "t", "nodes": {"n": {"type": node, "params": params}},
            "outputs": {"o": f"n.{port}"}}


def test_nested_arrays_and_tuples_round_trip_through_the_disk_cache(tmp_path, reg):
    r1 = nodegraph.run(g(), registry=reg, cache_dir=tmp_path / "c", targets=["n.rec", "n.j"], out_dir=tmp_path / "o")
    memory_for(tmp_path / "c").clear()
    r2 = nodegraph.run(g(), registry=reg, cache_dir=tmp_path / "c", targets=["n.rec", "n.j"])
    assert r2.report["nodes"]["n"]["cache"] == "hit"
    a, b = r1.outputs["o"], r2.outputs["o"]
    assert isinstance(b["loops"], list) and all(isinstance(x, np.ndarray) for x in b["loops"])
    assert [x.dtype for x in b["loops"]] == [x.dtype for x in a["loops"]]
    assert all(np.array_equal(x, y) for x, y in zip(a["loops"], b["loops"]))
    assert b["pair"] == (1, "a") and isinstance(b["pair"], tuple)
    assert np.array_equal(b["d"]["m"], np.eye(2)) and b["n"] == 7
    assert r2.outputs["n.j"]["t"] == (1, 2) and np.array_equal(r2.outputs["n.j"]["a"], [0, 1])
    t = get_type("test.Rec")
    assert t.digest(a) == t.digest(b)
    assert json.loads((tmp_path / "o" / "n.j.json").read_text()) == {"a": [0, 1], "t": [1, 2]}


@pytest.mark.parametrize("kind,msg", [("set", "type set cannot be stored"), ("intkeys", "keys must be strings")])
def test_unstorable_values_are_refused_by_the_check_naming_the_field(tmp_path, reg, kind, msg):
    with pytest.raises(InternalNodeError, match=msg) as e:
        nodegraph.run(g(kind), registry=reg, cache_dir=tmp_path / "c")
    assert "'n'" in str(e.value) and "rec" in str(e.value)


@pytest.mark.parametrize("kind,place", [("nan_array", "rec.phi"), ("nan_json", "j.r[1]")])
def test_nonfinite_outputs_fail_the_node(tmp_path, reg, kind, place):
    with pytest.raises(NodeError, match="NaN or infinite") as e:
        nodegraph.run(g(kind), registry=reg, cache_dir=tmp_path / "c", targets=["n.rec", "n.j"])
    assert e.value.node == "n" and place in str(e.value) and e.value.exit_code == 3
    if kind == "nan_array":
        assert "2 of 3 values" in str(e.value)


def test_declared_nonfinite_fields_pass(tmp_path, reg):
    r = nodegraph.run(g(node="test.AllowedInf"), registry=reg, cache_dir=tmp_path / "c")
    assert np.isinf(r.outputs["o"]["utilization"][1])


def _strict(text):
    def bad(c):
        raise ValueError(f"non-JSON literal {c}")
    return json.loads(text, parse_constant=bad)


def test_report_json_has_no_nan_literals(tmp_path, reg):
    out = tmp_path / "o"
    for _ in range(2):  # a miss, then a hit (metrics read back from the cache entry)
        memory_for(tmp_path / "c").clear()
        nodegraph.run(g(node="test.NaNMetric"), registry=reg, cache_dir=tmp_path / "c", out_dir=out)
        rep = _strict((out / "report.json").read_text())
        assert rep["nodes"]["n"]["metrics"] == {"ratio": None, "big": None}
    assert rep["nodes"]["n"]["cache"] == "hit"


def test_traceback_file_goes_beside_the_report(tmp_path, toy_registry):
    gr = {"format": "nodegraph", "format_version": 1, "name": "t",
          "nodes": {"f": {"type": "toy.Fail", "params": {"how": "bug"}}}, "outputs": {"y": "f.y"}}
    out = tmp_path / "out"
    with pytest.raises(InternalNodeError) as e:
        nodegraph.run(gr, registry=toy_registry, cache_dir=tmp_path / "c", out_dir=out)
    p = e.value.traceback_path
    assert p and str(out) in p and "ZeroDivisionError" in open(p).read()
    failed = json.loads((out / "report.failed.json").read_text())
    assert failed["error"]["traceback"] == p
    # the folder is still nodegraph's: the next run replaces it, tracebacks included
    gr["nodes"]["f"]["params"]["how"] = "none"
    nodegraph.run(gr, registry=toy_registry, cache_dir=tmp_path / "c", out_dir=out)
    assert not list(out.glob("traceback-*")) and not (out / "report.failed.json").exists()
    # without an output folder: the system temp folder
    gr["nodes"]["f"]["params"]["how"] = "bug"
    with pytest.raises(InternalNodeError) as e:
        nodegraph.run(gr, registry=toy_registry, cache_dir=tmp_path / "c")
    assert e.value.traceback_path and "nodegraph-tracebacks" in e.value.traceback_path
