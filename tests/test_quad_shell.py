"""QuadExtract on a real shell StressField: the shell_square example graph optimized coarsely
(FormStressOptimize numerics, nodes/formstress), then CrossField + QuadExtract."""
from __future__ import annotations

import numpy as np
import pytest
from test_quad import assert_quality_targets

from nodegraph.testing import run_node
from nodes.formstress import shell_examples
from nodes.quad.node import CrossField, QuadExtract


@pytest.fixture(scope="module")
def shell_square():
    field, _, _, _ = shell_examples.run_example("shell_square", target_vertices=500)
    boundary, _, _ = shell_examples.load_example("shell_square", 500)
    return field, boundary


def test_shell_square_quad_mesh(shell_square):
    field, boundary = shell_square
    out, m1 = run_node(CrossField, inputs={"field": field}, params={"smoothing": 0.05})
    assert m1["n_singularities"] > 0
    ell = 1.5  # m, on a 20 m square
    out2, m = run_node(QuadExtract, inputs={"cross": out["cross"], "boundary": boundary}, params={"edge_length": ell})
    mesh = out2["mesh"]
    assert_quality_targets(m)
    # the optimized surface aligns stress and curvature directions: quads are nearly planar
    assert m["planarity_mean"] < 0.01
    # vertices lie on the design surface: z interpolated from the triangle mesh, within its own range
    assert mesh["V"][:, 2].min() >= field["V"][:, 2].min() - 1e-9
    assert mesh["V"][:, 2].max() <= field["V"][:, 2].max() + 1e-9
    # all supports of the square are fixed: every boundary vertex carries code 2
    assert np.all(mesh["vertex_support"][mesh["boundary_vertex"]] == 2)
