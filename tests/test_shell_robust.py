"""Shell mode on boundaries that are not the examples: exact fixed support heights, the stopping rule and its
warning, the members' minimum weight (self-weight-only shells), user errors, and the block-elimination step
solver against a direct solve."""
import numpy as np
import pytest
import scipy.sparse as sp

from nodegraph.errors import NodeError
from nodegraph.testing import run_node
from nodes.boundary import make_boundary, triangulate_domain
from nodes.formstress.node import FormStressOptimize
from nodes.formstress.shell import ShellOptions, ShellProblem, _StepSolver, member_load, optimize_shell

DEMO = {"mode": "shell", "area_load_reference": "surface", "include_member_weight": True, "align_curvature": True}


def shell(polygon, z=0.0, support="fixed", n=160):
    b = make_boundary(polygon, z=z, support=support)
    return b, triangulate_domain(b, target_vertices=n)


def test_member_load_is_a_smooth_max_with_its_derivatives():
    """m_i = smax(mu |sigma_i|_e, w_min): within w_min/40 of the max of the two, derivatives by finite differences."""
    rng = np.random.default_rng(0)
    s1, s2 = rng.normal(scale=3.0, size=50), rng.normal(scale=3.0, size=50)
    mu, w, eps = 0.7, 1.2, 1e-4
    m, d1, d2 = member_load(s1, s2, mu, w, eps)
    exact = np.maximum(mu * np.sqrt(s1 ** 2 + eps), w) + np.maximum(mu * np.sqrt(s2 ** 2 + eps), w)
    assert np.all(m >= exact - 1e-12) and np.all(m <= exact + 2 * w / 40 + 1e-12)
    h = 1e-6
    fd1 = (member_load(s1 + h, s2, mu, w, eps)[0] - member_load(s1 - h, s2, mu, w, eps)[0]) / (2 * h)
    fd2 = (member_load(s1, s2 + h, mu, w, eps)[0] - member_load(s1, s2 - h, mu, w, eps)[0]) / (2 * h)
    assert np.allclose(d1, fd1, atol=1e-6) and np.allclose(d2, fd2, atol=1e-6)
    # without a minimum it is the fully stressed weight of section 4.1
    m0, _, _ = member_load(s1, s2, mu, 0.0, eps)
    assert np.allclose(m0, mu * (np.sqrt(s1 ** 2 + eps) + np.sqrt(s2 ** 2 + eps)))


def test_step_solver_equals_a_direct_solve_with_held_variables():
    """The block elimination (Schur complement on nodal s, phi) gives the minimizer of the step's quadratic with the
    held variables fixed, as a direct sparse solve of the reduced system does."""
    b, m = shell([[0, 0], [12, 0], [12, 8], [0, 8]], support=["fixed", "none", "free_z", "fixed"], n=80)
    prob = ShellProblem(m, b)
    var = prob.variables()
    cons, en = prob.families()
    from nodes.formstress.shell import _NormalEquations

    ne = _NormalEquations(prob, cons, en)
    rng = np.random.default_rng(2)
    X = var.x0 + 0.05 * rng.normal(size=var.size)
    ne.constraints(X)
    A, rhs = ne.normal_equations(X, 1)
    held = np.r_[prob.off["phi"] + prob.pin_idx, prob.off["s"] + prob.fixed_idx]
    x = _StepSolver(prob).solve(A, rhs, X, held)
    free = np.setdiff1d(np.arange(prob.N), held)
    A = sp.csr_matrix(A)
    ref = X.copy()
    ref[free] = sp.linalg.spsolve(A[free][:, free].tocsc(), rhs[free] - A[free][:, held] @ X[held])
    assert np.array_equal(x[held], X[held])
    assert np.abs(x - ref).max() < 1e-7 * (1 + np.abs(ref).max())


def within_bounds(met) -> bool:
    """Every constraint family's RMS below its bound of the stopping rule: alignment_tol for the direction families
    C6, C7, C7_boundary, tol for the others (docs/shell.md 'Stopping rule')."""
    bound = {"C6": met["alignment_tol"], "C7": met["alignment_tol"], "C7_boundary": met["alignment_tol"]}
    return all(v < bound.get(k, met["tol"]) for k, v in met["rms"].items() if v is not None and k != "handles")


def test_fixed_heights_exact_on_sloped_mixed_supports():
    """Sloped fixed edges, a free_z edge and an unsupported edge: every vertex with support 'fixed' ends at its
    given height (linear along the polygon edge) to rounding, converged or not (this mix does not converge within
    30 steps: docs/shell.md 'Limitations'), and the free_z / unsupported vertices move."""
    P = [[0, 0], [16, 0], [18, 10], [6, 14], [-2, 8]]
    b, m = shell(P, z=[0.0, 1.0, 2.5, 2.0, 0.5], support=["fixed", "fixed", "free_z", "none", "fixed"], n=180)
    field, met, _ = optimize_shell(m, b, ShellOptions(max_iterations=30, soft_support_iterations=10,
                                                      **{k: v for k, v in DEMO.items() if k != "mode"}))
    fixed = field["vertex_support"] == 2
    assert fixed.sum() > 20
    assert np.abs(field["V"][fixed, 2] - m["V"][fixed, 2]).max() < 1e-9
    assert met["support_height_error_m"] < 1e-9
    moved = field["vertex_support"] < 2
    assert np.abs(field["V"][moved, 2] - m["V"][moved, 2]).max() > 0.1


def test_sloped_square_converges_with_exact_heights():
    """Two sloped supported edges (heights 0 and 3 m): converged (every family below tol, target settled) with the
    fixed heights exact; the soft first phase had them off by millimetres."""
    b, m = shell([[0, 0], [16, 0], [16, 16], [0, 16]], z=[0.0, 0.0, 3.0, 3.0], n=160)
    field, met, _ = optimize_shell(m, b, ShellOptions(**{k: v for k, v in DEMO.items() if k != "mode"}))
    assert met["converged"] and within_bounds(met), met["rms"]
    fixed = field["vertex_support"] == 2
    assert np.abs(field["V"][fixed, 2] - m["V"][fixed, 2]).max() < 1e-9
    assert [p["phase"] for p in met["phases"]] == ["soft", "exact"]
    assert met["phases"][-1]["converged"]


def test_not_converged_warns_and_converged_does_not():
    b, m = shell([[0, 0], [14, 0], [14, 14], [0, 14]], n=150)
    out, met = run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b}, params=dict(DEMO))
    assert met["converged"] and met.get("warnings", []) == []
    assert within_bounds(met) and met["target_last_change_rel"] <= met["target_rtol"]
    _, met2 = run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b}, params=dict(DEMO, max_iterations=2))
    assert not met2["converged"] and met2["iterations"] == 2
    assert len(met2["warnings"]) == 1
    w = met2["warnings"][0]
    assert "not converged after 2 iterations" in w and "max_iterations 2" in w and "C8" in w


def test_self_weight_only_form_finds_with_the_members_weight():
    """Both surface loads zero: the load is the members' weight, at least min_member_weight_n_per_m /
    member_spacing_m per surface area and direction; the form is a real vault (rise of the same order as the loaded
    one), not a flat plate under a 0.01 N load."""
    b, m = shell([[0, 0], [14, 0], [14, 14], [0, 14]], n=150)
    _, loaded = run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b}, params=dict(DEMO))
    _, selfw = run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b},
                        params=dict(DEMO, panel_load_n_per_m2=0.0, area_load_n_per_m2=0.0))
    plan = 14.0 * 14.0
    w_min = 15.0 / 1.25  # N/m^2 per direction, the defaults
    assert selfw["total_load_n"] > 2 * w_min * plan * 0.999
    assert selfw["total_load_n"] < 2 * w_min * plan * 1.5
    assert selfw["converged"] and selfw.get("warnings", []) == []
    assert 0.3 * loaded["rise_m"] < selfw["rise_m"] < 3.0 * loaded["rise_m"]
    # no member weight and no surface load: nothing to form-find for
    with pytest.raises(NodeError) as e:
        run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b},
                 params=dict(DEMO, panel_load_n_per_m2=0.0, area_load_n_per_m2=0.0, include_member_weight=False))
    assert e.value.param == "area_load_n_per_m2" and e.value.exit_code == 3


def test_user_errors_are_node_errors():
    b, m = shell([[0, 0], [10, 0], [10, 8], [0, 8]], support="none", n=60)
    with pytest.raises(NodeError) as e:
        run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b}, params={"mode": "shell"})
    assert e.value.input == "boundary" and "no supported boundary edge" in str(e.value) and e.value.exit_code == 3
    b, m = shell([[0, 0], [10, 0], [10, 8], [0, 8]], n=60)
    with pytest.raises(NodeError) as e:
        run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b}, params={"mode": "shell", "weights": {"C9": 1}})
    assert e.value.param == "weights" and "C9" in str(e.value)
    with pytest.raises(NodeError) as e:
        run_node(FormStressOptimize, inputs={"mesh": m, "boundary": b},
                 params={"mode": "shell", "handles": [[1.0, 2.0]]})
    assert e.value.param == "handles"


def test_free_corner_conflict_and_corner_exemptions():
    """At a corner between two unsupported edges the free-edge rows Hphi t = 0 for both tangents leave only
    Hphi = 0, so (10) would read 0 = Fbar > 0 there: the corner is not in C8's vertex set. C7 is left out within
    corner_alignment_rings rings of a corner where an unsupported edge meets a supported one, and nowhere else."""
    P = [[0, 0], [14, 0], [14, 10], [0, 10]]
    b, m = shell(P, support=["fixed", "fixed", "none", "none"], n=160)
    prob = ShellProblem(m, b, ShellOptions())
    vc = np.asarray(m["vertex_corner"])
    free_corner = int(np.flatnonzero(vc == 3)[0])  # between edges 2 and 3, both unsupported
    mixed = np.flatnonzero((vc == 2) | (vc == 0))  # unsupported edge against a fixed one
    assert prob.free_corner_idx.tolist() == [free_corner]
    assert sorted(prob.mixed_corner_idx.tolist()) == sorted(mixed.tolist())
    assert free_corner not in prob.eq_idx and np.all(np.isin(np.flatnonzero(m["vertex_support"] <= 0),
                                                             np.r_[prob.eq_idx, free_corner]))
    # the free-edge rows at the corner, as a linear map of (phi_xx, phi_xy, phi_yy): full rank 3, so Hphi = 0
    rows = np.flatnonzero(prob.free_idx == free_corner)
    assert len(rows) == 2
    t = prob.free_t[rows]
    n_ = np.c_[t[:, 1], -t[:, 0]]
    M = np.r_[np.c_[t[:, 0] ** 2, 2 * t[:, 0] * t[:, 1], t[:, 1] ** 2],
              np.c_[n_[:, 0] * t[:, 0], n_[:, 0] * t[:, 1] + n_[:, 1] * t[:, 0], n_[:, 1] * t[:, 1]]]
    assert np.linalg.matrix_rank(M, tol=1e-9) == 3
    # ... with Hphi = 0 the residual of (10) at the corner is -Fbar, whatever the surface: the rows conflict
    var = prob.variables()
    X = var.x0.copy()
    for d in ("phi_xx", "phi_xy", "phi_yy"):
        X[prob.off[d] + free_corner] = 0.0
    prob.eq_idx = np.r_[prob.eq_idx, free_corner]
    r, _ = prob.fn_C8(X)
    assert r[-1] < -0.5 * prob.q_hat - 1e-3
    # C7's vertex set: everything but the 1-ring of the two mixed corners (and with 0 rings: everything)
    E = np.r_[m["F"][:, [0, 1]], m["F"][:, [1, 2]], m["F"][:, [2, 0]]]
    ring = set(mixed.tolist())
    ring |= {int(j) for i, j in E if i in mixed} | {int(i) for i, j in E if j in mixed}
    assert set(range(prob.n)) - set(prob.c7_idx.tolist()) == ring
    prob0 = ShellProblem(m, b, ShellOptions(corner_alignment_rings=0))
    assert len(prob0.c7_idx) == prob0.n and prob0.free_corner_idx.tolist() == [free_corner]


def test_stopping_rule_waits_for_the_alignment_ramp():
    """The stopping rule does not hold while C7's weight is still ramped up (random shell 14 of bench/robustness.py
    stopped after 16 steps, at 40 % of C7's weight, 28 % above its long runs' target). With bounds loose enough for
    the rule to hold at once, the run stops after 2 steps without the ramp and after exactly
    alignment_ramp_iterations steps (over both phases) with it."""
    b, m = shell([[0, 0], [14, 0], [14, 14], [0, 14]], n=120)
    opts = {k: v for k, v in DEMO.items() if k != "mode"} | {"tol": 10.0, "alignment_tol": 10.0, "target_rtol": 10.0}
    _, fast, _ = optimize_shell(m, b, ShellOptions(alignment_ramp_iterations=0, soft_support_iterations=0, **opts))
    assert fast["converged"] and fast["iterations"] == 2
    _, ramp, _ = optimize_shell(m, b, ShellOptions(alignment_ramp_iterations=13, soft_support_iterations=5, **opts))
    assert ramp["converged"] and ramp["iterations"] == 13
    assert [p["iterations"] for p in ramp["phases"]] == [5, 8]


def test_weight_continuation_factors_equal_scaled_weights():
    """rescale({family: f}) gives the same merit, A and b as families built with f times their weights (the constant
    linear families' parts of A0, b0 are updated, the others weighted per step)."""
    from nodes.formstress.shell import _NormalEquations
    from nodes.solver import Constraint

    b, m = shell([[0, 0], [12, 0], [12, 8], [0, 8]], support=["fixed", "none", "free_z", "fixed"], n=80)
    prob = ShellProblem(m, b)
    var = prob.variables()
    cons, en = prob.families()
    factors = {"C2": 4.0, "C8": 2.0, "free_edge": 3.0, "C7": 8.0}
    X = var.x0 + 0.05 * np.random.default_rng(4).normal(size=var.size)
    ne = _NormalEquations(prob, cons, en)
    ne.rescale(factors)
    scaled = [Constraint(c.name, c.fn, (lambda k, c=c: factors[c.name] * (c.weight(k) if callable(c.weight) else
                                                                         c.weight)) if c.name in factors else c.weight)
              for c in cons]
    ref = _NormalEquations(prob, scaled, en)
    for k in (1, 7):  # C7's weight is ramped (callable): checked at two steps
        m1, m2 = ne.constraints(X, k), ref.constraints(X, k)
        assert np.isclose(m1, m2, rtol=1e-12)
        A1, b1 = ne.normal_equations(X, k)
        A2, b2 = ref.normal_equations(X, k)
        assert abs(A1 - A2).max() <= 1e-10 * abs(A2).max()
        assert np.abs(b1 - b2).max() <= 1e-10 * np.abs(b2).max()
    assert ne.merit(7) == pytest.approx(m2, rel=1e-12)


def test_weight_continuation_converges_where_fixed_weights_stall():
    """Sloped mixed supports at 200 vertices: with fixed weights the guided projection settles with C7 above
    its bound; the continuation doubles the stalled families' weights and the run converges, heights exact."""
    P = [[0, 0], [16, 0], [18, 10], [6, 14], [-2, 8]]
    b, m = shell(P, z=[0.0, 1.0, 2.5, 2.0, 0.5], support=["fixed", "fixed", "free_z", "none", "fixed"], n=200)
    opts = {k: v for k, v in DEMO.items() if k != "mode"}
    _, fixed_w, _ = optimize_shell(m, b, ShellOptions(continuation_interval=0, max_iterations=150, **opts))
    assert not fixed_w["converged"] and "C7" in fixed_w["above_tol"]
    assert all(p["weight_factors"] == {} for p in fixed_w["phases"])
    field, met, _ = optimize_shell(m, b, ShellOptions(**opts))
    assert met["converged"] and within_bounds(met), met["rms"]
    factors = met["phases"][-1]["weight_factors"]
    assert factors.get("C7", 1.0) > 1.0 and max(factors.values()) <= 100.0
    assert met["support_height_error_m"] < 1e-9


def test_continuation_doubles_stalled_weights_and_reports_when_it_is_spent():
    """_continue_weights: a family above its bound that fell by less than 10 % over K evaluations gets twice its
    weight, capped at fmax; a family that fell, or is within its bound, keeps its weight; a stalled family already at
    fmax is not changed and marks the continuation spent (the step floor's cue)."""
    from types import SimpleNamespace

    from nodes.formstress.shell import _continue_weights

    class Sys:
        def __init__(self, hist, scale):
            self.hist, self.scale = hist, dict(scale)

        def rescale(self, factors):
            self.scale.update(factors)

    prob = SimpleNamespace(family_tol=lambda c: 1e-2 if c == "C7" else 1e-3)
    K = 3
    hist = {"C4": [5e-3, 5e-3, 5e-3, 4.8e-3],   # stalled, factor 1 -> 2
            "C5": [5e-3, 5e-3, 5e-3, 4.9e-3],   # stalled, factor 80 -> capped at 100
            "C8": [5e-3, 4e-3, 3e-3, 4.0e-3],   # fell by 20 %: unchanged
            "C7": [9e-3, 9e-3, 9e-3, 9e-3],     # within its bound (alignment_tol): unchanged
            "C1": [2e-3, 2e-3, 2e-3, 2e-3]}     # stalled at fmax: spent
    sys_ = Sys(hist, {"C4": 1.0, "C5": 80.0, "C8": 1.0, "C7": 1.0, "C1": 100.0})
    changed, spent = _continue_weights(prob, sys_, list(hist), K, 100.0)
    assert changed and spent
    assert sys_.scale == {"C4": 2.0, "C5": 100.0, "C8": 1.0, "C7": 1.0, "C1": 100.0}
    # without a family at fmax the continuation is not spent; with nothing stalled nothing changes
    sys_ = Sys({k: v for k, v in hist.items() if k != "C1"}, {"C4": 1.0, "C5": 1.0, "C8": 1.0, "C7": 1.0})
    assert _continue_weights(prob, sys_, ["C4", "C5", "C8", "C7"], K, 100.0) == (True, False)
    assert _continue_weights(prob, sys_, ["C8", "C7"], K, 100.0) == (False, False)


def test_a_spent_continuation_lowers_the_step_floor_and_the_2_cycle_converges(monkeypatch):
    """Random shell 8 of bench/robustness.py (seed 17: a quadrilateral with one free edge, 1100 vertices): C4 and C5
    reach the largest weight factor and C5 2-cycles at alpha = ALPHA_MIN; without the lowered floor the run ends
    at its budget above tol, with it the run converges, fixed heights exact."""
    import nodes.formstress.shell as shell_mod
    from nodes.oracle.random_boundaries import shell_case

    c = shell_case(17, 8)["boundary"]
    b = make_boundary(c["polygon"], z=c["z"], support=c["support"])
    m = triangulate_domain(b, target_vertices=c["target_vertices"])
    opts = ShellOptions(**{k: v for k, v in DEMO.items() if k != "mode"})
    _, met, _ = optimize_shell(m, b, opts)
    ph = met["phases"][-1]
    assert met["converged"] and within_bounds(met), met["rms"]
    assert ph["alpha_floor"] == shell_mod.ALPHA_MIN_SPENT < shell_mod.ALPHA_MIN and ph["alpha_floor_step"] is not None
    assert max(ph["weight_factors"].values()) == opts.continuation_max_factor
    assert met["support_height_error_m"] < 1e-9
    monkeypatch.setattr(shell_mod, "ALPHA_MIN_SPENT", shell_mod.ALPHA_MIN)  # the floor never lowered
    _, off, _ = optimize_shell(m, b, opts)
    assert not off["converged"] and off["iterations"] == opts.max_iterations and {"C4", "C5"} <= set(off["above_tol"])


def test_a_handle_is_a_pull_not_a_stopping_condition():
    """A handle pulled below the form the loads want is met only partly; the run still converges (every family but
    the handle within its bound, target settled), does not list the handle above tol, and ends nearer the handle's
    height than the same run without it."""
    b, m = shell([[0, 0], [14, 0], [14, 14], [0, 14]], n=150)
    opts = {k: v for k, v in DEMO.items() if k != "mode"}
    f0, free, _ = optimize_shell(m, b, ShellOptions(**opts))
    i = np.argmin(np.linalg.norm(f0["V"][:, :2] - 7.0, axis=1))
    z_low = 0.5 * f0["V"][i, 2]
    f1, met, _ = optimize_shell(m, b, ShellOptions(handles=[[7.0, 7.0, z_low]], **opts))
    assert met["rms"]["handles"] > met["tol"]  # not reached: a conflict with equilibrium and the target
    assert met["converged"] and met["iterations"] < met["max_iterations"] and "handles" not in met["above_tol"]
    assert abs(f1["V"][i, 2] - z_low) < abs(f0["V"][i, 2] - z_low)
