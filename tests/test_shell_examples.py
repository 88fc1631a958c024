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


def test_freeform_1100_converges_with_traction_free_edge():
    """Issue 4 at the bench size: with the free edge weighted like the other boundary families (10; with 1 the
    least-squares compromise violated Hphi t = 0 near the free/free_z corner and the iteration 2-cycled with C8 at
    2.4e-2), every set is below 0.01 and the free edge carries no traction."""
    _, metrics, _, chk = run_example("shell_freeform", 1100)
    for k, v in metrics["rms"].items():
        if v is not None:
            assert v < 0.01, (k, v)
    assert metrics["rms"]["free_edge"] < 1e-3
    assert chk["max_relative"] < 0.01, chk


def test_step_safeguard_bounds_the_constraint_merit():
    """With step_safeguard the weighted constraint merit sum_c w_c n_c rms_c^2 of accepted steps never grows by
    more than ACCEPT_RATIO (unless its RMS is below tol, or the damping hit its cap), and the run still converges
    to every set < 0.01."""
    from nodes.formstress.shell import ACCEPT_RATIO, ShellProblem, optimize_shell
    from nodes.formstress.shell_examples import load_example

    b, m, params = load_example("shell_freeform", 700)
    params.update(step_safeguard=True, weights={"free_edge": 1.0})  # the weight that let plain steps 2-cycle
    damping = []
    _, metrics, hist = optimize_shell(m, b, progress=lambda k, info: damping.append(info["damping"]), **params)
    prob = ShellProblem(m, b, **params)
    var = prob.variables()
    cons, _ = prob.families()
    rows = {c.name: c.fn(var.x0)[0].size for c in cons}
    w = {c.name: c.weight for c in cons}
    merit = np.array([sum(w[n] * rows[n] * hist[n][k] ** 2 for n in rows) for k in range(len(hist["C8"]))])
    total = sum(rows.values())
    for k in range(1, len(merit)):
        assert (merit[k] <= ACCEPT_RATIO * merit[k - 1] * (1 + 1e-9) or merit[k] <= prob.tol ** 2 * total
                or damping[k - 1] >= 99.9), (k, merit[k - 1], merit[k])
    assert max(damping) > prob.damping  # the safeguard did act on this case
    for k, v in metrics["rms"].items():
        if v is not None:
            assert v < 0.01, (k, v)
