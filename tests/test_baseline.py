"""Baseline mesh B of the Fig. 12 comparison (nodes/oracle/baseline.py): fair surface and clipped grid."""
import numpy as np
import pytest

from nodes.boundary import make_boundary, triangulate_domain
from nodes.geometry.mesh import vertex_areas
from nodes.oracle.baseline import (
    bilaplacian_energy,
    fair_surface,
    grid_quad_mesh,
    planform_mean_height,
    remeshed_quad_mesh,
    thin_plate_energy,
)
from nodes.quad import metrics as QM
from nodes.quad.extract import lift_to_surface
from nodes.records import SUPPORT_FIXED, SUPPORT_NONE


@pytest.fixture(scope="module")
def square():
    b = make_boundary([[0, 0], [8, 0], [8, 8], [0, 8]], z=0.0, support="fixed")
    return b, triangulate_domain(b, target_vertices=300)


@pytest.fixture(scope="module")
def vault():
    b = make_boundary([[0, 0], [10, 0], [10, 5], [0, 5]], z=0.0, support=["none", "fixed", "none", "fixed"])
    return b, triangulate_domain(b, target_vertices=300)


def test_thin_plate_energy_of_quadratics(square):
    """s^T Q s approximates the integral of |Hessian s|^2 over the 8 m x 8 m square (64 m^2): 0 for affine s,
    4 * 64 for x^2, 8 * 64 for x^2 + y^2, 2 * 64 for x y (the mixed FEM is within a few % at this size)."""
    _, m = square
    V, F = m["V"], m["F"]
    x, y = V[:, 0], V[:, 1]
    assert abs(thin_plate_energy(V, F, 3 * x - 2 * y + 1)) < 1e-8
    assert thin_plate_energy(V, F, x ** 2) == pytest.approx(4 * 64, rel=0.1)
    assert thin_plate_energy(V, F, x ** 2 + y ** 2) == pytest.approx(8 * 64, rel=0.1)
    assert thin_plate_energy(V, F, x * y) == pytest.approx(2 * 64, rel=0.1)


def test_affine_boundary_data_gives_the_plane():
    """With tilted boundary heights z = a x + b y + c and no rise constraint, the fair surface is that plane."""
    P = np.array([[0, 0], [6, 0], [7, 4], [1, 5]], float)
    z = 0.3 * P[:, 0] - 0.2 * P[:, 1] + 1.0
    b = make_boundary(P, z=z, support="fixed")
    m = triangulate_domain(b, target_vertices=200)
    fs = fair_surface(m)
    exact = 0.3 * m["V"][:, 0] - 0.2 * m["V"][:, 1] + 1.0
    assert np.abs(fs["V"][:, 2] - exact).max() < 1e-8
    assert fs["thin_plate_energy"] < 1e-10


@pytest.mark.parametrize("case", ["square", "vault"])
def test_fair_surface_constraints_and_fairness(case, request):
    _, m = request.getfixturevalue(case)
    h = 1.5
    fs = fair_surface(m, mean_height=h)
    V, F, s = fs["V"], fs["F"], fs["V"][:, 2]
    sup = m["vertex_support"] > SUPPORT_NONE
    # boundary conditions: supported heights kept, planform unchanged, the prescribed mean height
    assert np.abs(s[sup] - m["V"][sup, 2]).max() < 1e-12
    assert np.array_equal(V[:, :2], m["V"][:, :2])
    assert planform_mean_height(V, F) == pytest.approx(h, rel=1e-10)
    assert fs["thin_plate_energy"] == pytest.approx(thin_plate_energy(V, F), rel=1e-12)
    # it rises (a dome / vault, not flat) and sags nowhere below the supports
    assert s.max() > h and s.min() > -1e-9
    # fairer than feasible perturbations (same supported heights, same mean height)
    rng = np.random.default_rng(1)
    a = vertex_areas(V[:, :2], F)
    E_fair = fs["thin_plate_energy"]
    interior = ~m["boundary_vertex"]
    B_fair = bilaplacian_energy(V, F, s, interior)
    x, y = V[:, 0], V[:, 1]
    for k in range(3):
        d = rng.normal(size=len(V)) * 0.02 if k == 0 else 0.05 * np.sin((k + 1) * np.pi * x / np.ptp(x)) * np.cos(
            k * np.pi * y / np.ptp(y))
        d[sup] = 0.0
        d -= (a @ d) / a[~sup].sum() * (~sup)                 # keep the mean height
        assert abs(a @ d) < 1e-10
        s2 = s + d
        assert thin_plate_energy(V, F, s2) > E_fair
        assert bilaplacian_energy(V, F, s2, interior) > B_fair   # independent discretization agrees
    if case == "vault":
        # unsupported edges are free: the fair vault is not pinned to z = 0 there
        free_edge = m["boundary_vertex"] & (m["vertex_support"] == SUPPORT_NONE)
        assert s[free_edge].max() > 0.5 * h


def test_apex_constraint(square):
    _, m = square
    fs = fair_surface(m, apex=(4.0, 4.0, 2.0))
    i = np.argmin((m["V"][:, 0] - 4) ** 2 + (m["V"][:, 1] - 4) ** 2)
    assert fs["V"][i, 2] == pytest.approx(2.0, abs=1e-10)
    with pytest.raises(ValueError):
        fair_surface(m, apex=(4, 4, 2), mean_height=1.0)


@pytest.mark.parametrize("angle", [0.0, 30.0])
def test_grid_polymesh_contract(square, angle):
    b, m = square
    fs = fair_surface(m, mean_height=1.0)
    ell = 1.0
    q = grid_quad_mesh(fs, b, ell, angle_deg=angle)
    V, fv, fo = q["V"], q["face_vertices"], q["face_offsets"]
    n = len(V)
    assert fo[0] == 0 and fo[-1] == len(fv) and np.all(np.diff(fo) >= 3)
    assert fv.min() >= 0 and fv.max() < n and len(np.unique(fv)) == n      # every vertex is used
    assert q["boundary_vertex"].shape == (n,) and q["vertex_support"].dtype == np.int8
    # counter-clockwise seen from +z, no flipped faces
    assert np.all(QM.signed_areas_xy(V, fv, fo) > 0) and not q["flipped"].any()
    # faces tile the square exactly
    assert QM.signed_areas_xy(V, fv, fo).sum() == pytest.approx(64.0, rel=1e-9)
    # boundary vertices lie on the polygon and carry its support code; interior ones carry -1
    on_edge = (np.isclose(V[:, 0], 0) | np.isclose(V[:, 0], 8) | np.isclose(V[:, 1], 0) | np.isclose(V[:, 1], 8))
    assert np.array_equal(on_edge, q["boundary_vertex"])
    assert np.all(q["vertex_support"][on_edge] == SUPPORT_FIXED) and np.all(q["vertex_support"][~on_edge] == -1)
    # polygon corners are vertices
    for c in b["polygon"]:
        assert np.min(np.linalg.norm(V[:, :2] - c, axis=1)) < 1e-9
    assert sorted(q["polygon_corner"][q["polygon_corner"] >= 0].tolist()) == [0, 1, 2, 3]
    # lifted onto the fair surface: interior vertices at the surface height (barycentric on the planform mesh)
    z, _ = lift_to_surface(fs["V"], fs["F"], V[:, :2])
    assert np.abs(V[:, 2] - z).max() < 1e-12 and V[~on_edge, 2].min() > 0
    # a regular grid: interior edges have the grid spacing and the grid direction
    E, _ = QM.unique_edges(fv, fo)
    inner = ~q["boundary_vertex"][E].any(axis=1)
    d = V[E[inner, 1], :2] - V[E[inner, 0], :2]
    assert np.allclose(np.linalg.norm(d, axis=1), ell, rtol=1e-9)
    ang = np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 90.0
    assert np.allclose(np.minimum(ang - angle % 90, 90 - (ang - angle % 90)), 0.0, atol=1e-6)
    assert q["planarity"].shape == (len(fo) - 1,)


def test_remeshed_polymesh_contract():
    """Isotropic remeshing + triangle pairing: quad-dominant, tiles the polygon, corners and supports kept."""
    P = np.array([[0, 0], [9, -1], [10, 6], [4, 8], [-1, 5]], float)
    b = make_boundary(P, z=0.0, support=["fixed", "none", "fixed", "free_z", "fixed"])
    m = triangulate_domain(b, target_vertices=400)
    fs = fair_surface(m, mean_height=1.0)
    q = remeshed_quad_mesh(fs, b, 1.0)
    V, fv, fo = q["V"], q["face_vertices"], q["face_offsets"]
    sizes = np.diff(fo)
    assert set(np.unique(sizes)) <= {3, 4} and np.mean(sizes == 4) > 0.7
    assert fv.min() >= 0 and fv.max() < len(V) and len(np.unique(fv)) == len(V)
    A = QM.signed_areas_xy(V, fv, fo)
    assert A.min() > 0 and not q["flipped"].any()
    x, y = P[:, 0], P[:, 1]
    assert A.sum() == pytest.approx(0.5 * abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)), rel=1e-9)
    assert sorted(q["polygon_corner"][q["polygon_corner"] >= 0].tolist()) == list(range(len(P)))
    # a boundary vertex carries the code of its edge; the free edge (1) is "none", its ends take the stronger code
    E, cnt = QM.unique_edges(fv, fo)
    bnd_from_topology = np.zeros(len(V), bool)
    bnd_from_topology[E[cnt == 1].ravel()] = True
    assert np.array_equal(bnd_from_topology, q["boundary_vertex"])
    assert np.all(q["vertex_support"][~q["boundary_vertex"]] == -1)
    on_free = q["boundary_vertex"] & (q["polygon_corner"] < 0) & (q["vertex_support"] == SUPPORT_NONE)
    assert on_free.sum() >= 5
    z, _ = lift_to_surface(fs["V"], fs["F"], V[:, :2])
    assert np.abs(V[:, 2] - z).max() < 1e-12
