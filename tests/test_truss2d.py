"""TrussLP: least-volume member forces on a fixed 2D truss, checked on cases solved by hand."""
import numpy as np
import pytest

from nodegraph.errors import NodeError
from nodegraph.testing import run_node
from nodes.truss2d import TrussLP, cell_diagonals, equilibrium_operator, min_volume_forces


def test_two_opposite_forces_one_bar():
    # a tie of length d = 2 m pulled by F = 3 N at each end: f = +3 N (tension), sum |f| l = F d
    V = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 1.0]])
    E = np.array([[0, 1], [1, 2], [2, 0]])
    loads = np.array([[-3.0, 0.0], [3.0, 0.0], [0.0, 0.0]])
    f, fl, res = min_volume_forces(V, E, loads)
    assert f == pytest.approx([3.0, 0.0, 0.0], abs=1e-9)
    assert fl == pytest.approx(6.0)
    assert res < 1e-9


def test_pushing_gives_compression():
    V = np.array([[0.0, 0.0], [2.0, 0.0]])
    f, fl, _ = min_volume_forces(V, np.array([[0, 1]]), np.array([[3.0, 0.0], [-3.0, 0.0]]))
    assert f[0] == pytest.approx(-3.0)


def test_two_bar_truss_statically_determinate():
    # apex load P down at (0, h), supports modelled by reaction loads at (+-a, 0): each bar carries
    # the compression P / (2 sin alpha); Maxwell: sum f l = sum p . x is fixed for determinate trusses
    a, h, P = 3.0, 4.0, 10.0
    V = np.array([[-a, 0.0], [a, 0.0], [0.0, h]])
    E = np.array([[0, 2], [1, 2], [0, 1]])
    loads = np.array([[0.0, P / 2], [0.0, P / 2], [0.0, -P]])  # with a tie 0-1 the truss is stable
    f, fl, res = min_volume_forces(V, E, loads)
    L = np.hypot(a, h)
    N = P / 2 * L / h
    assert f[:2] == pytest.approx([-N, -N], rel=1e-9)
    assert f[2] == pytest.approx(N * a / L, rel=1e-9)  # the tie takes the horizontal thrust
    assert fl == pytest.approx(2 * N * L + N * a / L * 2 * a)


def test_redundant_truss_picks_the_shorter_load_path():
    # a load carried to a support either directly (one bar) or around (two bars): the LP takes the direct
    V = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.5]])
    E = np.array([[0, 1], [0, 2], [2, 1]])
    loads = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    f, fl, _ = min_volume_forces(V, E, loads)
    assert fl == pytest.approx(1.0) and abs(f[1]) < 1e-9 and abs(f[2]) < 1e-9


def test_equilibrium_operator_by_finite_work():
    # virtual work: the resultant on the vertices of member forces f, dotted with a displacement field u,
    # equals -sum f * (elongation rate of each member)
    rng = np.random.default_rng(1)
    V = rng.random((6, 2))
    E = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 0], [0, 3]])
    B, ell = equilibrium_operator(V, E)
    f, u = rng.standard_normal(len(E)), rng.standard_normal((6, 2))
    h = 1e-7
    elong = (np.linalg.norm((V + h * u)[E[:, 1]] - (V + h * u)[E[:, 0]], axis=1) - ell) / h
    assert (B @ f) @ u.ravel() == pytest.approx(-f @ elong, rel=1e-5)


def test_node_replaces_forces_and_reports_volume():
    V = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    E = np.array([[0, 1], [1, 2], [2, 0]])
    s = {"V": V, "edges": E, "axial_force": np.array([1.0, 2.0, 2.0]), "vertex_load": np.array([[-3.0, 0, 0], [3, 0, 0], [0, 0, 0]]),
         "face_vertices": np.array([0, 1, 2]), "face_offsets": np.array([0, 3]), "supported": np.zeros(3, bool)}
    out, m = run_node(TrussLP, inputs={"structure": s}, params={"allowable_stress_pa": 2.0})
    assert out["structure"]["axial_force"] == pytest.approx([3.0, 0.0, 0.0], abs=1e-9)
    assert m["sum_abs_f_l_n_m"] == pytest.approx(6.0) and m["volume_m3"] == pytest.approx(3.0)
    assert m["equilibrium_residual_rel_max"] < 1e-12
    s3 = dict(s, V=V + [0, 0, 1.0])
    with pytest.raises(NodeError, match="planar"):
        run_node(TrussLP, inputs={"structure": s3})
    # a load the truss cannot carry (perpendicular to a lone bar)
    s4 = dict(s, V=V[:2], edges=E[:1], vertex_load=np.array([[0, 1.0, 0], [0, -1.0, 0]]))
    with pytest.raises(NodeError, match="no member forces"):
        run_node(TrussLP, inputs={"structure": s4})


def test_cell_diagonals_let_the_lp_take_the_direct_path():
    # one unit quad cell in pure shear at its corners (tension along one diagonal, compression along the
    # other): the four sides alone cannot carry it; with the cell's diagonals the optimum is the X, sum 2
    V = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    E = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    fv, fo = np.arange(4), np.array([0, 4])
    assert np.array_equal(cell_diagonals(fv, fo, E), [[0, 2], [1, 3]])
    loads = np.array([[-0.5, -0.5, 0], [-0.5, 0.5, 0], [0.5, 0.5, 0], [0.5, -0.5, 0]])
    s = {"V": V, "edges": E, "axial_force": np.zeros(4), "vertex_load": loads, "face_vertices": fv, "face_offsets": fo}
    with pytest.raises(NodeError, match="no member forces"):
        run_node(TrussLP, inputs={"structure": s})
    out, m = run_node(TrussLP, inputs={"structure": s}, params={"add_cell_diagonals": True})
    assert m["sum_abs_f_l_n_m"] == pytest.approx(2.0)
    assert m["n_diagonals_used"] == 2 and m["equilibrium_residual_rel_max"] < 1e-12
    f = dict(zip(map(tuple, out["structure"]["edges"].tolist()), out["structure"]["axial_force"]))
    assert f[(0, 2)] == pytest.approx(np.sqrt(0.5)) and f[(1, 3)] == pytest.approx(-np.sqrt(0.5))
