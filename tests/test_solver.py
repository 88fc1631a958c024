"""Guided projection solver: convergence, stopping rule, history, backends, Jacobian checker."""
import numpy as np
import pytest
import scipy.sparse as sp

from nodes.solver import (
    Constraint,
    Energy,
    Variables,
    check_jacobian,
    coo_jacobian,
    make_backend,
    solve,
)
from nodes.solver.linalg import BandedBackend, cholmod_available


def circle_problem(n=40, seed=1):
    """Points p_i with |p_i|^2 = 1 (quadratic family), guided by closeness to random targets."""
    rng = np.random.default_rng(seed)
    targets = rng.normal(size=(n, 2)) * 1.5
    var = Variables()
    var.add("p", targets * 0.5 + 0.1)
    ip = var.indices("p")

    def unit(X):
        P = var.unpack(X, "p")
        phi = (P * P).sum(1) - 1.0
        J = coo_jacobian(np.arange(n)[:, None], ip, 2 * P, (n, var.size))
        return phi, J

    def close(X, k):
        return sp.identity(var.size, format="csr"), targets.ravel()

    return var, targets, unit, close


def test_variables_blocks():
    var = Variables()
    s1 = var.add("a", np.zeros((3, 2)))
    s2 = var.add("b", [1.0, 2.0])
    assert (s1.start, s1.stop, s2.start, s2.stop) == (0, 6, 6, 8)
    assert var.size == 8 and var.names == ["a", "b"]
    X = np.arange(8.0)
    assert var.unpack(X, "a").shape == (3, 2) and var.unpack(X, "a")[2, 1] == 5.0
    assert np.array_equal(var.x0, [0, 0, 0, 0, 0, 0, 1, 2])
    with pytest.raises(ValueError):
        var.add("a", [0.0])


def test_check_jacobian_detects_errors():
    var, _, unit, _ = circle_problem(n=10)
    X = var.x0 + 0.3
    assert check_jacobian(unit, X) < 1e-7

    def wrong(X):
        phi, J = unit(X)
        return phi, J * 1.01

    assert check_jacobian(wrong, X) > 5e-3
    # the random-direction path (N > full_max)
    assert check_jacobian(unit, X, full_max=5) < 1e-7
    assert check_jacobian(wrong, X, full_max=5) > 5e-3


def test_projection_onto_circle_converges():
    var, targets, unit, close = circle_problem()
    # a fixed energy weight leaves an O(weight) constraint residual (GP guides, it does not minimize);
    # a decreasing weight lets the iteration land on the constraint manifold
    res = solve(var, [Constraint("unit", unit, 1.0)], [Energy("close", close, lambda k: 1e-2 * 0.8 ** k)],
                max_iter=200, tol=1e-9, step_tol=1e-9)
    P = var.unpack(res.X, "p")
    assert res.converged and res.reason == "converged"
    assert np.abs(np.linalg.norm(P, axis=1) - 1).max() < 1e-8
    # the guiding energy pulls every point to the projection of its target onto the circle
    proj = targets / np.linalg.norm(targets, axis=1, keepdims=True)
    assert np.abs(P - proj).max() < 1e-3
    assert len(res.history["unit"]) == res.iterations + 1
    assert res.history["unit"][0] > 0.1 and res.rms["unit"] < 1e-9


def test_linear_constraints_exact_with_strong_weight():
    """min |X - t|^2 s.t. sum(X) = 1: GP with weight w converges to the penalty solution, which
    tends to the exact projection t + (1 - sum t)/n as w grows."""
    n = 8
    t = np.linspace(-1, 2, n)
    var = Variables()
    var.add("x", np.zeros(n))

    def lin(X):
        return np.array([X.sum() - 1.0]), sp.csr_matrix(np.ones((1, n)))

    res = solve(var, [Constraint("sum", lin, 1e6)], [Energy("close", lambda X, k: (sp.identity(n), t), 1.0)],
                max_iter=500, tol=1e-5, step_tol=1e-12, eps=1e-4)
    exact = t + (1 - t.sum()) / n
    assert np.abs(res.X - exact).max() < 1e-4


def test_callback_and_weight_schedule_and_max_iter():
    var, _, unit, close = circle_problem(n=12)
    seen = []
    res = solve(var, [Constraint("unit", unit, lambda k: 1.0 + k)], [Energy("close", close, 1e-3)], max_iter=50,
                callback=lambda k, X, h: (seen.append(k), k < 3)[1])
    assert res.reason == "callback" and res.iterations == 3 and seen == [0, 1, 2, 3]
    res2 = solve(var, [Constraint("unit", unit)], [Energy("close", close, 1e-3)], max_iter=2, tol=0.0)
    assert res2.reason == "max_iter" and not res2.converged and res2.iterations == 2
    info = []
    solve(var, [Constraint("unit", unit)], max_iter=2, tol=0.0, progress=lambda k, d: info.append((k, d)))
    assert [k for k, _ in info] == [1, 2] and "unit" in info[0][1]["rms"]


def _spd(n=300, seed=0):
    rng = np.random.default_rng(seed)
    J = sp.random(2 * n, n, density=8 / n, random_state=seed, format="csr")
    return (J.T @ J + 1e-6 * sp.identity(n)).tocsc(), rng.normal(size=n)


@pytest.mark.parametrize("name", ["splu", "banded", "auto"] + (["cholmod"] if cholmod_available() else []))
def test_backends_solve_and_reuse_analysis(name):
    A, b = _spd()
    be = make_backend(name)
    be.factorize(A)
    x = be.solve(b)
    assert np.linalg.norm(A @ x - b) / np.linalg.norm(b) < 1e-8
    A2 = A.copy()
    A2.data *= 1.5
    be.factorize(A2)
    x2 = be.solve(b)
    assert np.linalg.norm(A2 @ x2 - b) / np.linalg.norm(b) < 1e-8
    if name in ("cholmod", "banded"):
        assert be.n_analyze == 1 and be.n_factor == 2


def test_banded_backend_errors_and_multiple_rhs():
    A, b = _spd(200)
    be = make_backend("banded")
    be.factorize(A)
    B = np.c_[b, 2 * b]
    X = be.solve(B)
    assert np.linalg.norm(A @ X - B) / np.linalg.norm(B) < 1e-8
    assert 0 < be.bandwidth < 200
    # not positive definite: a clear LinAlgError, as from CHOLMOD
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
        be.factorize(A - 10 * sp.identity(200, format="csc") * abs(A).max())
    with pytest.raises(MemoryError, match="band storage"):
        BandedBackend(max_band_bytes=1e3).factorize(A)


def test_banded_backend_falls_back_when_the_band_is_too_wide():
    """A pattern over the band limits goes to the fallback (deterministically, named in ``name``), and a
    new pattern within them goes back to the band."""
    A, b = _spd(300, seed=3)
    be = BandedBackend(max_band_flops=10.0, fallback=make_backend("splu"))
    be.factorize(A)
    x = be.solve(b)
    assert be.name.startswith("banded (band too wide") and np.linalg.norm(A @ x - b) / np.linalg.norm(b) < 1e-8
    ref = make_backend("banded")
    ref.factorize(A)
    assert ref.name == "banded" and np.abs(ref.solve(b) - x).max() < 1e-9 * np.abs(x).max()
    be.max_band_flops = 1e12
    A2 = (A + sp.diags(np.ones(299), 1) * 1e-3 + sp.diags(np.ones(299), -1) * 1e-3).tocsc()
    be.factorize(A2)
    assert be.name == "banded" and np.linalg.norm(A2 @ be.solve(b) - b) / np.linalg.norm(b) < 1e-8


def test_backends_agree_on_gp():
    var, _, unit, close = circle_problem()
    a = solve(var, [Constraint("unit", unit)], [Energy("close", close, 1e-3)], max_iter=20, backend="splu")
    b = solve(var, [Constraint("unit", unit)], [Energy("close", close, 1e-3)], max_iter=20, backend="auto")
    assert np.abs(a.X - b.X).max() < 1e-9
    with pytest.raises(ValueError):
        make_backend("spsolve")


def test_sum_plus_diag_matches_generic_sum():
    """The in-place ε² diagonal shortcut of one step's matrix equals Σ terms + ε² I (with and without a
    full diagonal in the pattern, one or several terms)."""
    from nodes.solver.gp import _sum_plus_diag

    n, eps2 = 40, 1e-6
    I = sp.identity(n, format="csr") * eps2
    R = sp.random(n, n, density=0.1, random_state=5, format="csr")
    full = (R @ R.T + sp.identity(n)).tocsr()
    offd = (R + R.T).tocsr()
    offd.setdiag(0)
    offd.eliminate_zeros()
    for terms in ([full], [offd], [full, offd], [2.0 * full, 0.5 * offd]):
        ref = I.toarray() + sum(t.toarray() for t in terms)
        got = _sum_plus_diag([t.copy() for t in terms], eps2, I).toarray()
        assert np.abs(got - ref).max() < 1e-14
