"""Every graph shipped in graphs/ loads, validates and plans against the installed node library."""
import json
import re
from pathlib import Path

import pytest

import nodegraph
from nodegraph.api import prepare

GRAPHS = sorted((Path(__file__).resolve().parents[1] / "graphs").glob("*.json"))


def test_there_are_example_graphs():
    assert len(GRAPHS) >= 5


@pytest.mark.parametrize("path", GRAPHS, ids=lambda p: p.name)
def test_graph_validates_and_plans(path, tmp_path):
    errors = nodegraph.validate_graph(str(path))
    assert errors == [], [e.as_dict() if hasattr(e, "as_dict") else str(e) for e in errors]
    res = prepare(str(path))
    g = json.loads(path.read_text())
    assert set(res.order) == set(g["nodes"])
    rows = nodegraph.plan(str(path), cache_dir=str(tmp_path / "cache"))
    assert {r.node for r in rows} <= set(g["nodes"]) and rows, "plan computes nothing"
    for label, ref in (g.get("summary") or {}).items():
        node = ref.split(".")[0]
        assert node in g["nodes"], f"summary {label!r} names unknown node {node!r}"
    for name, ref in (g.get("outputs") or {}).items():
        node = ref.split(".")[0]
        assert node in g["nodes"], f"output {name!r} names unknown node {node!r}"


def test_graph_names_are_unique_and_docs_describe_the_present():
    names = [json.loads(p.read_text())["name"] for p in GRAPHS]
    assert len(names) == len(set(names)), names
    history = re.compile(r"\b(first|second|third|fourth|fifth|this|last) (session|round)\b", re.I)
    for p in GRAPHS:
        doc = json.loads(p.read_text()).get("doc", "")
        assert doc.strip(), f"{p.name} has no doc string"
        assert not history.search(doc), f"{p.name}: the doc tells the history of the work: {doc!r}"
