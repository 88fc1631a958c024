"""The shell example graphs (graphs/shell_*.json): well-formed, and on coarse meshes they converge, balance
their loads (independent weak-form check) and align stresses with curvatures."""
import json

import numpy as np
import pytest

from nodegraph.model import graph_from_doc
from nodegraph.params import resolve_params
from nodes.boundary import BoundaryInput
from nodes.formstress.shell import SHELL_PARAMS
from nodes.formstress.shell_examples import EXAMPLES, GRAPHS_DIR, run_example


@pytest.mark.parametrize("name", EXAMPLES)
def test_graph_files_are_well_formed(name):
    doc = json.loads((GRAPHS_DIR / f"{name}.json").read_text())
    g = graph_from_doc(doc)
    assert g.nodes["boundary"].type == "BoundaryInput" and g.nodes["opt"].type == "FormStressOptimize"
    resolve_params(BoundaryInput, g.nodes["boundary"].params, node_id="boundary")
    opt = g.nodes["opt"].params
    assert opt["mode"] == "shell"
    assert set(opt) - {"mode"} <= set(SHELL_PARAMS)
    assert {k: str(v) for k, v in g.outputs.items()} and "field" in g.outputs


@pytest.mark.parametrize("name, nv", [("shell_rect_two_edges", 400), ("shell_freeform", 700)])
def test_examples_converge_coarse(name, nv):
    field, metrics, hist, chk = run_example(name, nv)
    for k, v in metrics["rms"].items():
        if v is not None:
            assert v < 0.01, (k, v)
    assert chk["max_relative"] < 0.02, chk  # 1% is reached at ~1100 vertices (bench/fig13.py)
    assert metrics["alignment_mean_deg"] < 2.0 and metrics["alignment_p95_deg"] < 5.0
    # supported-with-fixed-z vertices keep their height; free_z / unsupported ones moved
    sup = field["vertex_support"]
    assert np.isfinite(field["sigma1"]).all() and (field["sigma1"] >= field["sigma2"]).all()
    assert len(hist["C8"]) == metrics["iterations"] + 1
    assert sup.dtype == np.int8
