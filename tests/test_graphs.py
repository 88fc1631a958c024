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


def test_demo_chain_end_to_end_on_a_coarse_mesh(tmp_path):
    """The default graph, every node from BoundaryInput to ExportUSD, on a coarse mesh: the run ends ok
    without warnings, the scene is written, and the structure it delivers passes the design checks the
    graph promises (alpha_cr >= 3 in every ULS combination, utilization <= 1, SLS within its limit,
    planar panels in equilibrium)."""
    from pxr import Usd

    demo = Path(__file__).resolve().parents[1] / "graphs" / "demo.json"
    r = nodegraph.run(str(demo), overrides={"boundary.target_vertices": 300, "edge_length": 2.5},
                      out_dir=str(tmp_path / "out"), cache_dir=str(tmp_path / "cache"), quiet=True)
    assert r.report["status"] == "ok" and r.report["warnings"] == []
    s = r.report["summary"]
    assert s["elastic critical load factor alpha_cr (lowest ULS)"] >= 3.0
    assert s["max utilization"] <= 1.0 and s["SLS displacement / limit"] <= 1.0
    assert s["steel mass (kg)"] >= s["steel mass, first-order checks only (kg)"]
    assert s["planarity max (diag. dist. / mean edge)"] < 1e-6 and s["equilibrium residual / total load"] < 1e-6
    fem = r.outputs["fem"]
    assert len(fem["alpha_cr"]) == sum(t == "ULS" for t in fem["combination_types"]) >= 5
    assert min(fem["alpha_cr"]) == pytest.approx(s["elastic critical load factor alpha_cr (lowest ULS)"])
    stage = Usd.Stage.Open(str(tmp_path / "out" / "scene.usdc"))
    members = stage.GetPrimAtPath("/World/Members")
    assert list(members.GetAttribute("nodegraph:alphaCr").Get()) == pytest.approx(list(fem["alpha_cr"]))
    assert "buckling" in stage.GetPrimAtPath("/World").GetVariantSets().GetVariantSet("fem").GetVariantNames()
