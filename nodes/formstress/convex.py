"""Convex (SOCP) solve of the discretized 2D problem of :mod:`nodes.formstress.plane`.

For a symmetric H = [[a, b], [b, c]], |λ₁| + |λ₂| = max(|λ₁+λ₂|, |λ₁-λ₂|) = max(|a + c|, ‖(a - c, 2b)‖)
(the nuclear norm). With t_v ≥ |a+c| and t_v ≥ ‖(a-c, 2b)‖ per vertex and s_k ≥ |jump_k| per boundary
incidence, minimizing Σ A_v t_v + Σ L_k s_k is a second-order cone program, solved with cvxpy +
Clarabel: the true optimum of the same discretization the guided projection works on.
"""
from __future__ import annotations

import time

import numpy as np

from .plane import PlaneProblem

__all__ = ["solve_conic", "solve_plane_convex"]

#: what is tried, in order, after the requested solver fails (cvxpy SolverError or no optimal status):
#: Clarabel with its other linear solver and more regularization, then SCS (first-order, tight tolerances)
FALLBACKS = (
    ("CLARABEL", {"direct_solve_method": "qdldl", "static_regularization_constant": 1e-7, "max_iter": 400,
                  "tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7}),
    ("CLARABEL", {"direct_solve_method": "faer", "presolve_enable": False, "max_iter": 400}),
    ("SCS", {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 50_000}),
)


def solve_conic(prob, solver: str = "CLARABEL", verbose: bool = False, fallbacks=FALLBACKS, **solver_opts) -> dict:
    """Solve the cvxpy problem with ``solver``; on a solver failure (cvxpy SolverError, or a status other
    than optimal / optimal_inaccurate) try each (solver, options) of ``fallbacks`` in turn. Returns
    {"solver": the one that succeeded, "attempts": [(solver, outcome), ...]}; raises RuntimeError naming
    every attempt when none succeeds."""
    import cvxpy as cp

    attempts = []
    for name, opts in ((solver, solver_opts),) + tuple(fallbacks):
        if name not in cp.installed_solvers():
            attempts.append((name, "not installed"))
            continue
        try:
            prob.solve(solver=name, verbose=verbose, **opts)
        except (cp.error.SolverError, ValueError, ArithmeticError) as e:
            attempts.append((name, f"{type(e).__name__}: {e}"))
            continue
        if prob.status in ("optimal", "optimal_inaccurate"):
            attempts.append((name, prob.status))
            return {"solver": name, "attempts": attempts}
        attempts.append((name, f"status {prob.status}"))
    raise RuntimeError("conic solve failed: " + "; ".join(f"{n}: {o}" for n, o in attempts))


def solve_plane_convex(pb: PlaneProblem, *, solver: str = "CLARABEL", verbose: bool = False, **solver_opts):
    """Returns (u, info) with info = {"target" (scaled), "status", "time_s", "solve_time_s"}."""
    import cvxpy as cp

    t0 = time.perf_counter()
    nI = len(pb.interior)
    u = cp.Variable(nI)
    a = pb.Dxx @ u + pb.hxx0
    b = pb.Dxy @ u + pb.hxy0
    c = pb.Dyy @ u + pb.hyy0
    t = cp.Variable(pb.n)
    cons = [t >= cp.abs(a + c), cp.SOC(t, cp.vstack([a - c, 2 * b]), axis=0)]
    obj = pb.area @ t
    if len(pb.jlen) and pb.jumps_free:
        s = cp.Variable(len(pb.jlen))
        cons.append(s >= cp.abs(pb.Jn @ u + pb.jn0))
        obj = obj + pb.jlen @ s
    elif len(pb.jlen):  # no boundary members: the normal derivative of phi follows the strip's
        cons.append(pb.Jn @ u + pb.jn0 == 0)
    prob = cp.Problem(cp.Minimize(obj), cons)
    used = solve_conic(prob, solver=solver, verbose=verbose, **solver_opts)
    if u.value is None:
        raise RuntimeError(f"convex 2D solve failed: status {prob.status}")
    uval = np.asarray(u.value, dtype=np.float64)
    st = prob.solver_stats
    return uval, {"target": pb.target(uval), "status": prob.status, "time_s": time.perf_counter() - t0,
                  "solver": used["solver"], "n_solver_attempts": len(used["attempts"]),
                  "solve_time_s": float(st.solve_time) if st and st.solve_time is not None else None,
                  "iterations": int(st.num_iters) if st and st.num_iters is not None else None}
