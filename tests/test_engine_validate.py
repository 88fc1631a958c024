"""Validation: every error names the node id and the JSON pointer; all errors are collected."""

import pytest

import nodegraph
from nodegraph.errors import GraphError, ValidationErrors
from nodegraph.validate import apply_overrides


def base():
    return {
        "format": "nodegraph", "format_version": 1, "name": "toy",
        "params": {"k": {"type": "float", "default": 3.0, "min": 0.0, "max": 10.0}},
        "nodes": {
            "src": {"type": "toy.Source", "params": {"n": 5}},
            "sc": {"type": "toy.Scale", "params": {"factor": {"param": "k"}}, "inputs": {"x": {"from": "src.values"}}},
            "sum": {"type": "toy.Sum", "inputs": {"x": {"from": "sc.y"}}},
        },
        "outputs": {"total": "sum.total"},
    }


def errors_of(doc, reg, overrides=None):
    return nodegraph.validate_graph(doc, registry=reg, overrides=overrides)


def one(errs, node, pointer, words):
    hits = [e for e in errs if e.node == node and e.pointer == pointer]
    assert hits, f"no error for node {node!r} at {pointer}; got {[str(e) for e in errs]}"
    text = str(hits[0])
    for w in words:
        assert w in text, (w, text)
    assert repr(node) in text and pointer in text  # the printed message names node and pointer
    return hits[0]


def test_valid_graph_has_no_errors(toy_registry):
    assert errors_of(base(), toy_registry) == []


def test_unknown_node_type_suggests(toy_registry):
    d = base()
    d["nodes"]["sc"]["type"] = "toy.Scal"
    e = one(errors_of(d, toy_registry), "sc", "/nodes/sc/type", ["unknown node type", "toy.Scal"])
    assert "toy.Scale" in e.hint


def test_unknown_input_port(toy_registry):
    d = base()
    d["nodes"]["sum"]["inputs"]["xx"] = {"from": "sc.y"}
    e = one(errors_of(d, toy_registry), "sum", "/nodes/sum/inputs/xx", ["unknown input port", "xx"])
    assert "'x'" in e.hint


def test_unknown_output_port(toy_registry):
    d = base()
    d["nodes"]["sum"]["inputs"]["x"] = {"from": "sc.yy"}
    one(errors_of(d, toy_registry), "sum", "/nodes/sum/inputs/x/from", ["unknown output port", "yy"])


def test_link_to_unknown_node(toy_registry):
    d = base()
    d["nodes"]["sum"]["inputs"]["x"] = {"from": "nope.y"}
    one(errors_of(d, toy_registry), "sum", "/nodes/sum/inputs/x/from", ["unknown node", "nope"])


def test_type_mismatch(toy_registry):
    d = base()
    d["nodes"]["sum"]["inputs"]["x"] = {"from": "src.count"}  # int into array
    one(errors_of(d, toy_registry), "sum", "/nodes/sum/inputs/x/from", ["type mismatch", "array", "int"])


def test_graph_param_type_mismatch_on_input(toy_registry):
    d = base()
    d["params"]["s"] = {"type": "str", "default": "a"}
    d["nodes"]["sum"]["inputs"]["offset"] = {"param": "s"}
    one(errors_of(d, toy_registry), "sum", "/nodes/sum/inputs/offset/param", ["type mismatch", "str"])


def test_missing_required_input(toy_registry):
    d = base()
    del d["nodes"]["sum"]["inputs"]["x"]
    one(errors_of(d, toy_registry), "sum", "/nodes/sum/inputs/x", ["missing required input", "'x'"])


def test_cycle_names_the_nodes(toy_registry):
    d = base()
    d["nodes"]["a"] = {"type": "toy.Scale", "inputs": {"x": {"from": "b.y"}}}
    d["nodes"]["b"] = {"type": "toy.Scale", "inputs": {"x": {"from": "a.y"}}}
    errs = errors_of(d, toy_registry)
    cyc = [e for e in errs if "cycle" in e.message]
    assert len(cyc) == 1
    assert "a -> b -> a" in cyc[0].message or "b -> a -> b" in cyc[0].message
    assert cyc[0].node in ("a", "b") and cyc[0].pointer.startswith(f"/nodes/{cyc[0].node}/inputs/x")


def test_param_wrong_type(toy_registry):
    d = base()
    d["nodes"]["src"]["params"]["n"] = "five"
    one(errors_of(d, toy_registry), "src", "/nodes/src/params/n", ["must be an integer"])


def test_param_out_of_range(toy_registry):
    d = base()
    d["nodes"]["src"]["params"]["n"] = 0
    one(errors_of(d, toy_registry), "src", "/nodes/src/params/n", [">= 1"])


def test_param_bad_choice(toy_registry):
    d = base()
    d["nodes"]["sum"]["params"] = {"mode": "meen"}
    one(errors_of(d, toy_registry), "sum", "/nodes/sum/params/mode", ["must be one of", "mean"])


def test_unknown_param_suggests_closest(toy_registry):
    d = base()
    d["nodes"]["sc"]["params"]["factr"] = 2.0
    e = one(errors_of(d, toy_registry), "sc", "/nodes/sc/params/factr", ["unknown parameter", "factr"])
    assert "factor" in e.hint


def test_graph_param_out_of_range_via_override(toy_registry):
    errs = errors_of(base(), toy_registry, overrides={"k": 11.0})
    assert any(e.pointer == "/params/k" and "<= 10" in e.message for e in errs)


def test_unknown_override_suggests(toy_registry):
    g = nodegraph.load_graph(base())
    with pytest.raises(ValidationErrors) as ei:
        apply_overrides(g, {"kk": 1, "srcc.n": 3})
    msgs = [str(e) for e in ei.value.errors]
    assert any("unknown graph parameter 'kk'" in m and "'k'" in m for m in msgs)
    assert any("no node 'srcc'" in m and "'src'" in m for m in msgs)


def test_override_of_node_param_is_checked(toy_registry):
    errs = errors_of(base(), toy_registry, overrides={"src.nn": 3})
    one(errs, "src", "/nodes/src/params/nn", ["unknown parameter"])


def test_all_errors_are_collected(toy_registry):
    d = base()
    d["nodes"]["src"]["params"]["n"] = -1
    d["nodes"]["sc"]["params"]["factr"] = 2.0
    d["nodes"]["sum"]["type"] = "toy.Summ"
    errs = errors_of(d, toy_registry)
    assert {e.node for e in errs} >= {"src", "sc", "sum"}
    assert len(errs) >= 3


def test_schema_errors_have_pointers(toy_registry):
    d = base()
    d["nodes"]["sc"]["inputs"]["x"] = [1, 2, 3]  # literals are not allowed on inputs
    d["nodes"]["src"]["colour"] = "red"
    errs = errors_of(d, toy_registry)
    one(errs, "sc", "/nodes/sc/inputs/x", ["link", "params"])
    assert any(e.node == "src" and e.pointer == "/nodes/src" and "colour" in e.message for e in errs)


def test_newer_format_version_refused(toy_registry):
    d = base()
    d["format_version"] = 2
    errs = errors_of(d, toy_registry)
    assert len(errs) == 1 and "newer" in errs[0].message and errs[0].pointer == "/format_version"


def test_malformed_json_reports_line_and_column(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text('{\n  "format": "nodegraph",\n  "nodes": {,}\n}\n')
    with pytest.raises(GraphError) as ei:
        nodegraph.load_graph(p)
    assert "line 3" in str(ei.value) and "column" in str(ei.value)


def test_bad_output_reference(toy_registry):
    d = base()
    d["outputs"]["nope"] = "sum.tot"
    errs = errors_of(d, toy_registry)
    assert any(e.pointer == "/outputs/nope" and "tot" in e.message for e in errs)
