"""Planarize (issue 6): constraint Jacobians, the independent checker, and planarization in equilibrium
on synthetic quad meshes (barrel vault on two supported edges, paraboloid dome, hanging net, 2D truss)."""
import numpy as np
import pytest

from nodegraph.testing import run_node
from nodes.boundary import make_boundary
from nodes.planarize import (
    Planarize,
    PlanarizeOptions,
    equilibrium_matrix,
    exact_force_densities,
    planarize,
)
from nodes.planarize import families as fam
from nodes.planarize.synthetic import barrel_case, dome_case, grid_mesh, polymesh
from nodes.planarize.topology import fairness_stencils, fan_triangulate, poly_topology
from nodes.planarize_check import equilibrium_residuals, face_planarity, lumped_loads
from nodes.solver import Variables, check_jacobian

# --------------------------------------------------------------------------------------------------
# synthetic meshes: nodes/planarize/synthetic.py


def verify(out, V_in, fv, fo, panel=500.0, member=165.0, mode="shell", forces=None):
    """Recompute loads and residuals from scratch (independent of the optimizer's variables)."""
    Vo = out["V"]
    if mode == "shell":
        P = lumped_loads(Vo, fv, fo, out["edges"], panel, member)
    else:
        P = out["vertex_load"]
    R = equilibrium_residuals(Vo, out["edges"], out["axial_force"], P)
    res = np.linalg.norm(R, axis=1)
    total = np.linalg.norm(P, axis=1).sum()
    return P, R, res, total


# --------------------------------------------------------------------------------------------------
# finite-difference checks of every constraint family
@pytest.fixture(scope="module")
def mixed_mesh():
    """A small mesh with quads, two triangles and a pentagon, randomly perturbed."""
    V, _fv, _fo, _bnd, _loop = grid_mesh(3, 2, noise=0.1)        # vertices j*4 + i, 6 quads
    Vx = np.r_[V, [(V[7] + V[11]) / 2 + [0.3, 0.0, 0.2]]]   # vertex 12 on the boundary edge (7, 11)
    faces = [[0, 1, 5], [0, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [4, 5, 9, 8], [5, 6, 10, 9], [6, 7, 12, 11, 10]]
    fv2 = np.concatenate([np.asarray(f, np.int64) for f in faces])
    fo2 = np.r_[0, np.cumsum([len(f) for f in faces])].astype(np.int64)
    Vx = Vx + 0.05 * np.random.default_rng(3).normal(size=Vx.shape)
    return Vx, fv2, fo2


def _vars(Vx, top, extra=()):
    var = Variables()
    rng = np.random.default_rng(1)
    var.add("V", Vx)
    var.add("n", rng.normal(size=(top.nf, 3)))
    var.add("q", rng.normal(size=top.m))
    var.add("l", rng.uniform(0.5, 2, size=top.m))
    var.add("A", rng.normal(size=(top.nf, 3)))
    var.add("a", rng.uniform(0.5, 2, size=top.nf))
    var.add("lam", rng.normal(size=top.m))
    return var


def test_jacobians_finite_differences(mixed_mesh):
    Vx, fv, fo = mixed_mesh
    top = poly_topology(fv, fo, len(Vx))
    assert sorted(set(top.deg.tolist())) == [3, 4, 5]
    var = _vars(Vx, top)
    N = var.size
    iV, iN, iq, il, iA, ia, ilam = (var.indices(k) for k in ("V", "n", "q", "l", "A", "a", "lam"))
    cv, cf = top.face_vertices, top.corner_face
    free = np.zeros(len(Vx), bool)
    free[[4, 5, 6, 12]] = True
    P_ext = np.random.default_rng(2).normal(size=(len(Vx), 3))
    poly = np.array([[-0.5, -0.5], [11, -0.7], [10.5, 10.4], [-0.2, 10.1]])
    glide_v = np.array([0, 1, 2, 3, 7], np.int64)
    fams = {
        "planarity": fam.planarity_family(iV, iN, cv, cv[top.corner_next], cf, N),
        "unit_normal": fam.unit_normal_family(iN, N),
        "edge_length": fam.edge_length_family(iV, il, top.edges, N),
        "vector_area": fam.vector_area_family(iV, iA, cv, cf, top.corner_next, top.corner_prev, N),
        "area": fam.area_family(iA, ia, N),
        "equilibrium": fam.equilibrium_family(iV, iq, top.edges, free, P_ext, N, il=il, mu=0.7, ia=ia, p_area=1.3,
                                              corner_vertex=cv, corner_face=cf, deg=top.deg),
        "equilibrium_direct": fam.equilibrium_family(
            iV, iq, top.edges, free, P_ext, N,
            extra=fam.direct_load_family(iV, top.edges, free, N, mu=0.7, p_area=1.3, corner_vertex=cv,
                                         corner_face=cf, corner_next=top.corner_next, corner_prev=top.corner_prev,
                                         deg=top.deg)),
        "sign+": fam.sign_family(iq, ilam, 1.0, N),
        "sign-": fam.sign_family(iq, ilam, -1.0, N),
        "zero": fam.zero_family(iq[:3], N),
        "fixed": fam.fixed_family(iV[[0, 3]].ravel(), np.zeros(6), N),
        "glide": fam.glide_family(iV, glide_v, poly, N, heights=np.array([0.1, 0.5, -0.3, 0.2]),
                                  height_verts=np.array([1, 2, 3], np.int64)),
    }
    X = var.x0
    for name, fn in fams.items():
        err = check_jacobian(fn, X, h=1e-6)
        assert err < 1e-6, (name, err)


def test_vector_area_matches_polygon_area(mixed_mesh):
    Vx, fv, fo = mixed_mesh
    top = poly_topology(fv, fo, len(Vx))
    var = Variables()
    var.add("V", Vx)
    var.add("A", np.zeros((top.nf, 3)))
    fn = fam.vector_area_family(var.indices("V"), var.indices("A"), top.face_vertices, top.corner_face,
                                top.corner_next, top.corner_prev, var.size)
    phi, _ = fn(var.x0)                       # = -1/2 sum v_k x v_{k+1}
    S = -phi.reshape(-1, 3)
    for f in range(top.nf):                   # Newell's formula with the face centroid as origin
        P = Vx[fv[fo[f]:fo[f + 1]]]
        C = P - P.mean(0)
        ref = 0.5 * np.cross(C, np.roll(C, -1, axis=0)).sum(0)
        assert np.allclose(S[f], ref, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# the independent checker against analytic values
def test_face_planarity_analytic():
    h = 0.3
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, h], [0, 1, 0]], float)
    pl = face_planarity(V, np.arange(4), np.array([0, 4]))
    # diagonals (1,1,h) from p0 and (-1,1,0) from p1: distance h / sqrt(2h^2 + 4)
    dist = h / np.sqrt(2 * h * h + 4)
    mean_edge = (2 + 2 * np.sqrt(1 + h * h)) / 4
    assert pl[0] == pytest.approx(dist / mean_edge, rel=1e-12)
    Vp = V.copy()
    Vp[2, 2] = 0.0
    assert face_planarity(Vp, np.arange(4), np.array([0, 4]))[0] < 1e-15


def test_lumped_loads_and_tripod_equilibrium():
    # unit square panel: p/4 per corner; a member of length 2: w*1 per end
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    P = lumped_loads(V, np.arange(4), np.array([0, 4]), np.array([[0, 2]]), area_load=100.0, member_weight=10.0)
    assert np.allclose(P[:, :2], 0) and np.allclose(P[[1, 3], 2], -25.0)
    assert np.allclose(P[[0, 2], 2], -25.0 - 10.0 * np.sqrt(2) / 2)
    # tripod: apex (0,0,1) over three supports on the unit circle; load -W at the apex;
    # each leg carries N = -W / (3 sin alpha), sin alpha = 1/sqrt(2)  (compression)
    t = 2 * np.pi * np.arange(3) / 3
    Vt = np.r_[[[0, 0, 1.0]], np.c_[np.cos(t), np.sin(t), np.zeros(3)]]
    E = np.array([[0, 1], [0, 2], [0, 3]])
    W = 1200.0
    N = -W / (3 / np.sqrt(2)) * np.ones(3)
    load = np.zeros((4, 3))
    load[0, 2] = -W
    R = equilibrium_residuals(Vt, E, N, load)
    assert np.linalg.norm(R[0]) < 1e-9 * W
    assert np.allclose(R[1:, 2].sum(), -W)       # supports: minus the reactions, sum = the load


def test_equilibrium_matrix_agrees_with_checker(mixed_mesh):
    Vx, fv, fo = mixed_mesh
    top = poly_topology(fv, fo, len(Vx))
    q = np.random.default_rng(4).normal(size=top.m)
    free = np.ones(len(Vx), bool)
    Cq = (equilibrium_matrix(Vx, top.edges, free) @ q).reshape(-1, 3)
    L = np.linalg.norm(Vx[top.edges[:, 1]] - Vx[top.edges[:, 0]], axis=1)
    R = equilibrium_residuals(Vx, top.edges, q * L, np.zeros((len(Vx), 3)))
    assert np.allclose(Cq, R, atol=1e-12)


def test_fairness_stencils_vanish_on_a_plane_grid():
    V, fv, fo, bnd, loop = grid_mesh(5, 4, h=0.0)
    V[:, 2] = 0.3 * V[:, 0] - 0.2 * V[:, 1] + 1.0          # affine: every second difference is 0
    top = poly_topology(fv, fo, len(V))
    S = fairness_stencils(top, V, bnd, exclude=loop[[0, 5, 9, 14]])
    assert S.shape[0] > 0 and np.abs(S @ V).max() < 1e-12
    assert np.abs(S @ (V ** 2)).max() > 1e-3                # but not on a quadratic


def test_fan_triangulation_covers_faces(mixed_mesh):
    Vx, fv, fo = mixed_mesh
    top = poly_topology(fv, fo, len(Vx))
    T = fan_triangulate(top)
    assert len(T) == int(np.sum(top.deg - 2))


# --------------------------------------------------------------------------------------------------
# planarization in equilibrium
def test_barrel_vault_planar_and_in_equilibrium():
    V, fv, fo, bnd, vs, B = barrel_case(nx=8, bump=0.03)
    out = planarize(V, fv, fo, boundary_vertex=bnd, vertex_support=vs, polygon=B["polygon"], polygon_z=B["z"])
    info = out["info"]
    pl_in = face_planarity(V, fv, fo)
    pl = face_planarity(out["V"], fv, fo)
    assert pl.max() < 5e-3 and pl.mean() < 1e-3
    assert pl.max() < 1e-2 * pl_in.max()                    # the input was 100x less planar
    P, R, res, total = verify(out, V, fv, fo)
    free = ~out["supported"]
    assert res[free].max() < 1e-6 * total
    assert info["equilibrium_residual_rel_max"] < 1e-6
    # global equilibrium: the reactions at the supports carry the whole load
    assert R[out["supported"], 2].sum() == pytest.approx(P[:, 2].sum(), rel=1e-9)
    # boundary conditions: supported edges x = 0 / 10 and z = 0 stay; free edges stay on y = 0 / 10
    sup = out["supported"]
    x_sup = out["V"][sup, 0]
    assert np.allclose(out["V"][sup, 2], 0.0, atol=1e-6)
    assert np.allclose(np.minimum(np.abs(x_sup), np.abs(10 - x_sup)), 0.0, atol=1e-6)
    fe = bnd & ~sup
    assert np.allclose(np.minimum(out["V"][fe, 1], 10 - out["V"][fe, 1]), 0.0, atol=1e-6)
    # an arch under dead load: compression dominates
    assert np.sum(out["axial_force"] < 0) > np.sum(out["axial_force"] > 0)
    assert info["mean_movement_rel"] < 0.05


def test_compression_only_dome_and_tension_only_net():
    V, fv, fo, bnd, vs, B = dome_case(nx=6, bump=0.02)
    out = planarize(V, fv, fo, boundary_vertex=bnd, vertex_support=vs, polygon=B["polygon"], polygon_z=B["z"],
                    opts=PlanarizeOptions(compression_only=True))
    _P, _R, res, total = verify(out, V, fv, fo)
    assert np.all(out["axial_force"] <= 0.0)
    assert res[~out["supported"]].max() < 1e-6 * total
    assert face_planarity(out["V"], fv, fo).max() < 5e-3
    # the hanging net (dome upside down) carries the same load in tension
    V, fv, fo, bnd, vs, B = dome_case(nx=6, bump=0.02, sign=-1.0)
    out = planarize(V, fv, fo, boundary_vertex=bnd, vertex_support=vs, polygon=B["polygon"], polygon_z=B["z"],
                    opts=PlanarizeOptions(tension_only=True))
    _P, _R, res, total = verify(out, V, fv, fo)
    assert np.all(out["axial_force"] >= 0.0) and np.sum(out["axial_force"] > 0) > 0.5 * len(out["edges"])
    assert res[~out["supported"]].max() < 1e-6 * total


def test_load_models_agree_and_fixed_vertices_stay():
    V, fv, fo, bnd, vs, B = barrel_case(nx=6, bump=0.03)
    fixed = [24, 17]
    outs = [planarize(V, fv, fo, boundary_vertex=bnd, vertex_support=vs, polygon=B["polygon"], polygon_z=B["z"],
                      opts=PlanarizeOptions(load_model=lm, fixed_vertices=fixed)) for lm in ("auxiliary", "direct")]
    for out in outs:
        assert np.allclose(out["V"][fixed], V[fixed], atol=1e-6)
        _P, _R, res, total = verify(out, V, fv, fo)
        assert res[~out["supported"]].max() < 1e-6 * total
    # same problem, same start: the two formulations land on nearby solutions of the same constraints
    # (not identical: the damping of the step also acts on the auxiliaries)
    L = outs[0]["info"]["mean_edge_length_m"]
    assert np.abs(outs[0]["V"] - outs[1]["V"]).max() < 0.01 * L
    assert np.allclose(outs[0]["vertex_load"].sum(0), outs[1]["vertex_load"].sum(0), rtol=1e-4)


def test_truss2d_self_equilibrated_corner_forces():
    V, fv, fo, bnd, _loop = grid_mesh(6, 6, h=0.0, bump=0.2)
    V[:, 2] = 0.0
    f = 1000.0
    forces = [[-f, -f], [f, -f], [f, f], [-f, f]]                 # pulls the corners apart diagonally
    B = make_boundary([[0, 0], [10, 0], [10, 10], [0, 10]], forces=forces)
    mesh = polymesh(V, fv, fo, bnd, np.full(len(V), -1, np.int8))
    outs, metrics = run_node(Planarize, inputs={"mesh": mesh, "boundary": B})
    S = outs["structure"]
    assert metrics["mode"] == "truss2d" and np.all(S["V"][:, 2] == 0.0)
    R = equilibrium_residuals(S["V"], S["edges"], S["axial_force"], S["vertex_load"])
    total = 4 * np.hypot(f, f)
    assert np.linalg.norm(R, axis=1).max() < 1e-6 * total        # every vertex, corners included
    corners = [0, 6, 48, 42]
    assert np.allclose(S["vertex_load"][corners, :2], forces)
    assert np.allclose(S["V"][corners, :2], V[corners, :2], atol=1e-6)  # corners stay (rigid-body modes pinned)
    # Maxwell: Σ fℓ = Σ F·x; each corner force f√2 points away from the centre at distance 5√2 m: 10 f per corner
    T, C = metrics["load_path_tension_n_m"], metrics["load_path_compression_n_m"]
    assert abs((T - C) - 40 * f) < 1e-6 * 40 * f


def test_node_outputs_structure_record_and_metrics():
    V, fv, fo, bnd, vs, B = barrel_case(nx=6, bump=0.03)
    design = {"V": grid_mesh(6, 6, kind="barrel")[0]}
    Vd, Fd = design["V"], fan_triangulate(poly_topology(fv, fo, len(V)))
    field = {"V": Vd, "F": Fd}
    outs, metrics = run_node(Planarize, inputs={"mesh": polymesh(V, fv, fo, bnd, vs), "boundary": B, "field": field},
                             params={"panel_load_n_per_m2": 400.0, "area_load_n_per_m2": 100.0})
    S = outs["structure"]
    m = len(S["edges"])
    assert S["edges"].dtype == np.int64 and S["axial_force"].shape == (m,) and S["force_density"].shape == (m,)
    L = np.linalg.norm(S["V"][S["edges"][:, 1]] - S["V"][S["edges"][:, 0]], axis=1)
    assert np.allclose(S["axial_force"], S["force_density"] * L)
    assert S["area_load_n_per_m2"] == 500.0
    P = lumped_loads(S["V"], S["face_vertices"], S["face_offsets"], S["edges"], 500.0, 165.0)
    assert np.allclose(S["vertex_load"], P)
    assert np.all(S["residual"][S["supported"]] == 0.0)
    assert metrics["planarity_max"] < 5e-3 and metrics["equilibrium_residual_rel_max"] < 1e-6
    # load-path metrics: Σ|f|ℓ = 2 Σ_T fℓ + loads x height + thrust, closing with the structure's own forces
    lp = [metrics[f"load_path_{k}_n_m"] for k in ("tension", "compression", "loads", "thrust")]
    assert np.isclose(lp[0] + lp[1], np.sum(np.abs(S["axial_force"]) * L))
    assert abs((lp[0] + lp[1]) - (2 * lp[0] + lp[2] + lp[3])) < 1e-6 * (lp[0] + lp[1])
    assert 0 < metrics["hausdorff_rel_span"] < 0.01
    assert np.allclose(S["planarity"], face_planarity(S["V"], S["face_vertices"], S["face_offsets"]))


def test_exact_force_densities_solve_a_consistent_system():
    # geometry in equilibrium for a known q (tripod): the LSQR correction recovers a balancing q
    t = 2 * np.pi * np.arange(3) / 3
    Vt = np.r_[[[0, 0, 1.0]], np.c_[np.cos(t), np.sin(t), np.zeros(3)]]
    E = np.array([[0, 1], [0, 2], [0, 3]])
    free = np.array([True, False, False, False])
    load = np.zeros((4, 3))
    load[0, 2] = -1.0
    q, res = exact_force_densities(Vt, E, free, load, np.zeros(3))
    assert res < 1e-12 and np.allclose(q, -1 / 3)
    q, res = exact_force_densities(Vt, E, free, load, np.zeros(3), sign=-1)
    assert res < 1e-12 and np.all(q <= 0)


def test_truss2d_without_polygon_gliding_pins_rigid_body_modes():
    V, fv, fo, bnd, _loop = grid_mesh(4, 4, h=0.0, bump=0.1)
    V[:, 2] = 0.0
    f = 10.0
    forces = [[-f, 0.0], [f, 0.0], [f, 0.0], [-f, 0.0]]                 # pulls apart in x
    B = make_boundary([[0, 0], [10, 0], [10, 10], [0, 10]], forces=forces)
    out = planarize(V, fv, fo, boundary_vertex=bnd, polygon=B["polygon"], polygon_forces=B["forces"], glide=False)
    R = equilibrium_residuals(out["V"], out["edges"], out["axial_force"], out["vertex_load"])
    assert np.linalg.norm(R, axis=1).max() < 1e-6 * 4 * f
    assert np.allclose(out["V"][0, :2], V[0, :2], atol=1e-6)
    # tension ties carry the pull: the sum of x-forces across a section between the loaded corners
    # equals 2f (section x = 3.75, between the grid lines x = 2.5 and 5, through no vertex: at x = 5
    # the boundary vertices sit exactly on the section and their chords would not be counted)
    E, N = out["edges"], out["axial_force"]
    x = out["V"][:, 0]
    assert np.abs(x - 3.75).min() > 0.5
    cut = (x[E[:, 0]] - 3.75) * (x[E[:, 1]] - 3.75) < 0
    d = out["V"][E[cut, 1]] - out["V"][E[cut, 0]]
    ux = np.abs(d[:, 0]) / np.linalg.norm(d, axis=1)           # x-component of the unit vector, oriented +x
    assert np.sum(N[cut] * ux) == pytest.approx(2 * f, rel=1e-6)


def test_node_reports_user_errors():
    from nodegraph.errors import NodeError

    V, fv, fo, bnd, vs, B = barrel_case(nx=3, bump=0.0)
    Vx = np.r_[V, [[50.0, 50.0, 0.0]]]                          # a vertex no face uses
    mesh = polymesh(Vx, fv, fo, np.r_[bnd, False], np.r_[vs, -1].astype(np.int8))
    with pytest.raises(NodeError, match="belong to no face"):
        run_node(Planarize, inputs={"mesh": mesh, "boundary": B})
    with pytest.raises(NodeError, match="exclude each other"):
        run_node(Planarize, inputs={"mesh": polymesh(V, fv, fo, bnd, vs), "boundary": B},
                 params={"compression_only": True, "tension_only": True})


def test_quadextract_mesh_with_boundary_polygons():
    """A real QuadExtract output (boundary triangles and pentagons, polygon_corner, free_z supports)
    on the synthetic dome StressField of nodes.quad.synthetic, planarized with its design surface."""
    from nodes.quad.node import CrossField, QuadExtract
    from nodes.quad.synthetic import make_case

    field, boundary, _ = make_case("curvature", "dome", target_vertices=1500, support="free_z")
    cr, _ = run_node(CrossField, inputs={"field": field})
    qm, _ = run_node(QuadExtract, inputs={"cross": cr["cross"], "boundary": boundary}, params={"edge_length": 0.3})
    mesh = qm["mesh"]
    deg = np.diff(mesh["face_offsets"])
    outs, metrics = run_node(Planarize, inputs={"mesh": mesh, "boundary": boundary, "field": field})
    S = outs["structure"]
    pl = face_planarity(S["V"], S["face_vertices"], S["face_offsets"])
    assert pl[deg >= 4].max() < 5e-3 and pl[deg == 4].mean() < 1e-3
    P = lumped_loads(S["V"], S["face_vertices"], S["face_offsets"], S["edges"], 500.0, 165.0)
    R = equilibrium_residuals(S["V"], S["edges"], S["axial_force"], P)
    free = ~S["supported"]
    assert np.linalg.norm(R, axis=1)[free].max() < 1e-6 * np.linalg.norm(P, axis=1).sum()
    assert metrics["hausdorff_rel_span"] < 0.01
    # corners stay on the polygon corners; boundary vertices stay on the polygon (x, y)
    pc = mesh["polygon_corner"]
    assert np.allclose(S["V"][pc >= 0, :2], boundary["polygon"][pc[pc >= 0]], atol=1e-6)
    xy = S["V"][mesh["boundary_vertex"], :2]
    assert np.allclose(np.abs(xy).max(axis=1), 2.0, atol=1e-6)          # the square [-2, 2]^2


@pytest.mark.parametrize("h", [2.0, -1.5])  # an arch (compression) and a hanging cable (tension)
def test_load_path_theorem_on_two_bars(h):
    """Maxwell: Σ fℓ = Σ F·x. Two bars from supports (±a, 0, 0) to (0, 0, h) under a load P at the apex:
    |f| = P ℓ / (2|h|) each, so Σ|f|ℓ = P (a² + h²)/|h|; with the origin at the supports' centroid the load
    term is P h and the reactions' term (thrust H = P a / (2h) per support) is P a²/h."""
    from nodes.planarize_check import load_path

    a, P = 3.0, 1000.0
    V = np.array([[-a, 0, 0], [a, 0, 0], [0, 0, h]])
    E = np.array([[0, 2], [1, 2]])
    ell = np.hypot(a, h)
    f = np.full(2, -P * ell / (2 * h))  # tension positive: compression for h > 0
    load = np.zeros((3, 3))
    load[2, 2] = -P
    out = load_path(V, E, f, load, np.array([True, True, False]))
    assert np.isclose(out["sum_abs_fl_n_m"], P * (a * a + h * h) / abs(h))
    assert np.isclose(out["load_term_n_m"], P * h)
    assert np.isclose(out["reaction_term_n_m"], P * a * a / h)
    assert np.isclose(out["tension_fl_n_m"], 0.0 if h > 0 else out["sum_abs_fl_n_m"])
    assert abs(out["identity_residual_n_m"]) < 1e-9 * out["sum_abs_fl_n_m"]
    # wrong forces leave a residual at the free vertex, and the identity no longer closes
    bad = load_path(V, E, 1.1 * f, load, np.array([True, True, False]))
    assert abs(bad["identity_residual_n_m"]) > 1e-3 * bad["sum_abs_fl_n_m"]
