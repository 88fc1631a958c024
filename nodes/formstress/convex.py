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

__all__ = ["solve_plane_convex"]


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
    if len(pb.jlen):
        s = cp.Variable(len(pb.jlen))
        cons.append(s >= cp.abs(pb.Jn @ u + pb.jn0))
        obj = obj + pb.jlen @ s
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver=solver, verbose=verbose, **solver_opts)
    if u.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
        raise RuntimeError(f"convex 2D solve failed: status {prob.status}")
    uval = np.asarray(u.value, dtype=np.float64)
    st = prob.solver_stats
    return uval, {"target": pb.target(uval), "status": prob.status, "time_s": time.perf_counter() - t0,
                  "solve_time_s": float(st.solve_time) if st and st.solve_time is not None else None,
                  "iterations": int(st.num_iters) if st and st.num_iters is not None else None}
