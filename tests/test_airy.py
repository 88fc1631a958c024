"""AiryStrip: hand-computed cases, closure (equilibrium), sign convention, node errors."""
import numpy as np
import pytest

from nodegraph.errors import NodeError
from nodegraph.testing import run_node
from nodes.airy import AiryStrip, EquilibriumError, J, airy_strip, strip_boundary_data
from nodes.boundary import make_boundary


def test_rotation_is_counter_clockwise():
    assert np.allclose(J @ [1.0, 0.0], [0.0, 1.0])


def test_rectangle_corner_loads_by_hand():
    """W x H rectangle, forces (∓P, 0) at the corners (two ties along the long edges).
    grad: 0, J(P,0) = (0,P), (0,2P), (0,P); phi at the vertices: 0, 0, P H, P H."""
    W, H, P = 2.0, 1.0, 3.0
    poly = np.array([[0, 0], [W, 0], [W, H], [0, H]])
    f = np.array([[-P, 0], [P, 0], [P, 0], [-P, 0]])
    s = airy_strip(poly, f)
    assert np.allclose(s["grad"], [[0, 0], [0, P], [0, 2 * P], [0, P]])
    assert np.allclose(s["gamma"], [0, 0, -P * H, 0])
    assert np.allclose(s["phi_vertex"], [0, 0, P * H, P * H])
    assert np.allclose(s["closure_gradient"], 0) and abs(s["closure_value"]) < 1e-12
    # continuity: consecutive strips agree at their common vertex
    g, c = s["grad"], s["gamma"]
    for j in range(4):
        v = poly[j]
        assert np.isclose(g[j - 1] @ v + c[j - 1], g[j] @ v + c[j])


def test_triangle_by_hand():
    """Triangle (0,0), (1,0), (0,1) with f0 = (-1,-1), f1 = (1,0), f2 = (0,1): net force 0, net moment
    0 (the lines of action meet at the origin). grad_1 = J f1 = (0,1), grad_2 = (0,1) + J f2 = (-1,1);
    gamma_1 = -<J f1, v1> = 0, gamma_2 = 0 - <J f2, v2> = 0; phi(v2) = <(0,1), (0,1)> = 1."""
    poly = np.array([[0.0, 0], [1, 0], [0, 1]])
    f = np.array([[-1.0, -1], [1, 0], [0, 1]])
    s = airy_strip(poly, f)
    assert np.allclose(s["grad"], [[0, 0], [0, 1], [-1, 1]])
    assert np.allclose(s["gamma"], [0, 0, 0])
    assert np.allclose(s["phi_vertex"], [0, 0, 1])
    # gradient jumps equal J f at every vertex, closing up at vertex 0
    jumps = np.roll(s["grad"], -1, axis=0) - s["grad"]
    assert np.allclose(jumps, np.roll(f, -1, axis=0) @ J.T)


def test_boundary_values_along_edges():
    poly = np.array([[0.0, 0], [2, 0], [2, 1], [0, 1]])
    f = np.array([[-1.0, 0], [1, 0], [1, 0], [-1, 0]])
    s = airy_strip(poly, f)
    pts = np.array([[1.0, 0], [2, 0.5], [1, 1], [0, 0.5]])
    phi, g = strip_boundary_data(s, pts, np.array([0, 1, 2, 3]))
    assert np.allclose(phi, [0, 0.5, 1, 0.5])  # phi = y on the sides, 0 at the bottom, H at the top
    assert np.allclose(g, s["grad"])


def test_not_in_equilibrium_states_residual():
    poly = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    with pytest.raises(EquilibriumError, match=r"net force \(1, 0\) N"):
        airy_strip(poly, np.array([[0.0, 0], [1, 0], [0, 0], [0, 0]]))
    # zero net force but a couple: states the moment
    with pytest.raises(EquilibriumError, match="net moment 1 N\\*m"):
        airy_strip(poly, np.array([[0.0, -1], [0, 1], [0, 0], [0, 0]]))
    with pytest.raises(EquilibriumError) as e:
        airy_strip(poly, np.array([[0.0, -1], [0, 1], [0, 0], [0, 0]]))
    assert np.allclose(e.value.residual, [0, 0, 1])


def test_node_and_errors():
    b = make_boundary([[0, 0], [2, 0], [2, 1], [0, 1]], forces=[[-1, 0], [1, 0], [1, 0], [-1, 0]])
    out, met = run_node(AiryStrip, inputs={"boundary": b})
    assert np.allclose(out["strip"]["phi_vertex"], [0, 0, 1, 1]) and met["net_force_N"] == 0
    nof = make_boundary([[0, 0], [2, 0], [2, 1], [0, 1]])
    with pytest.raises(NodeError) as e:
        run_node(AiryStrip, inputs={"boundary": nof})
    assert e.value.input == "boundary"
    bad = dict(b, forces=np.array([[-1.0, 0], [1, 0], [1, 0.5], [-1, 0]]))
    with pytest.raises(NodeError, match="not in equilibrium") as e:
        run_node(AiryStrip, inputs={"boundary": bad})
    assert e.value.input == "boundary"
