"""Local-fit derivative operators: exact on polynomials of the fit degree, boundary included; mesh helpers."""
import numpy as np
import pytest

from nodes.boundary import make_boundary, triangulate_domain
from nodes.geometry.derivatives import fit_operators
from nodes.geometry.mesh import boundary_edges, edges, ring_matrix, vertex_areas


@pytest.fixture(scope="module")
def mesh():
    b = make_boundary([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]])  # L-shape: reentrant corner
    return triangulate_domain(b, target_vertices=600)


def poly(x, y, deg):
    """A polynomial of degree deg and its exact derivatives."""
    f = 1 + 2 * x - 3 * y + 0.5 * x * x - 1.5 * x * y + 2 * y * y
    d = {"x": 2 + x - 1.5 * y, "y": -3 - 1.5 * x + 4 * y, "xx": 1 + 0 * x, "xy": -1.5 + 0 * x, "yy": 4 + 0 * x}
    if deg == 3:
        f = f + x ** 3 - 2 * x * y * y + 0.3 * y ** 3 + 0.7 * x * x * y
        d["x"] = d["x"] + 3 * x * x - 2 * y * y + 1.4 * x * y
        d["y"] = d["y"] - 4 * x * y + 0.9 * y * y + 0.7 * x * x
        d["xx"] = d["xx"] + 6 * x + 1.4 * y
        d["xy"] = d["xy"] - 4 * y + 1.4 * x
        d["yy"] = d["yy"] - 4 * x + 1.8 * y
        d.update({"xxx": 6 + 0 * x, "xxy": 1.4 + 0 * x, "xyy": -4 + 0 * x, "yyy": 1.8 + 0 * x})
    return f, d


@pytest.mark.parametrize("deg", [2, 3])
def test_exact_on_polynomials(mesh, deg):
    V2, F = mesh["V"][:, :2], mesh["F"]
    D = fit_operators(V2, F, degree=deg)
    f, d = poly(V2[:, 0], V2[:, 1], deg)
    assert set(D) == set(d)
    for k, exact in d.items():
        assert D[k].shape == (len(V2), len(V2))
        err = np.abs(D[k] @ f - exact).max()
        assert err < 1e-7 * (1 + np.abs(exact).max()), (k, err)  # boundary vertices included


def test_converges_on_smooth_function():
    """Degree 3: the Hessian error on sin(3x)cos(2y) falls when the mesh is refined (h -> h/2)."""
    b = make_boundary([[0, 0], [1, 0], [1, 1], [0, 1]])
    errs = []
    for h in (0.1, 0.05):
        m = triangulate_domain(b, edge_length=h)
        V2 = m["V"][:, :2]
        D = fit_operators(V2, m["F"], degree=3)
        g = np.sin(3 * V2[:, 0]) * np.cos(2 * V2[:, 1])
        inner = ~m["boundary_vertex"]
        errs.append(np.abs(D["xx"] @ g + 9 * g)[inner].max())
    assert errs[1] < 0.6 * errs[0]


def test_mesh_helpers(mesh):
    V2, F = mesh["V"][:, :2], mesh["F"]
    A = vertex_areas(V2, F)
    assert abs(A.sum() - 3.0) < 1e-12  # L-shape area
    E = edges(F)
    assert len(E) == len(V2) + len(F) - 1  # Euler: V - E + F = 1 (disk)
    be = boundary_edges(F)
    assert len(be) == mesh["boundary_vertex"].sum()
    # boundary edges run counter-clockwise: sum of cross products = 2 * area
    p, q = V2[be[:, 0]], V2[be[:, 1]]
    assert abs(0.5 * np.sum(p[:, 0] * q[:, 1] - p[:, 1] * q[:, 0]) - 3.0) < 1e-12
    R1 = ring_matrix(F, 1)
    assert np.all(R1.diagonal() == 1) and R1.nnz == len(V2) + 2 * len(E)
