"""Planarization in equilibrium: the post-processing of Kilian et al. 2017, § 3.3 step 3 (Fig. 6d),
"exactly the problem solved by Tang et al. [2014]", with the project's guided projection solver.

:func:`planarize` takes a polygon mesh (mostly quads) that is nearly planar and nearly in
equilibrium and returns one whose faces are planar and whose members, with force densities q_e
(axial force N_e = q_e l_e, tension positive), balance the loads at every vertex that is not
supported. See :mod:`nodes.planarize.families` for the constraint families.

Units and scaling. Internally the geometry is divided by the mean edge length ``L`` and the loads
by a load scale ``P`` (the mean vertex load in shells, the mean |boundary force| in 2D), so that
positions, unit normals, force densities ``q L / P`` and every residual are O(1) and the weights
compare the families directly (see :mod:`nodes.solver.gp`, "Scaling and weights").

Procedure:

1. optional guided projection with all constraints and the guiding energies (closeness to the
   design surface, polyline fairness, a weak anchor to the input positions), ``iterations`` steps
   (default 0);
2. projection onto the constraints: the least-distance Gauss-Newton projection to the *input*
   (:func:`least_distance_projection`, ``projection="nearest"``, default), then the GP polish with the
   energies' weights multiplied by ``polish_factor`` (default 0), until every family's RMS < tol;
3. exact force densities: at the final geometry, vertex equilibrium is *linear* in q; it is solved
   by sparse least squares (Cholesky of C^T C + delta I with refinement, on the correction of the
   GP's q, with an active set for compression-only / tension-only), so that the forces match the
   geometry to round-off;
4. verification with :mod:`nodes.planarize_check` (independent code).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from nodegraph.options import option
from nodes import planarize_check as chk
from nodes.solver import BACKENDS, Constraint, Energy, Variables, make_backend, solve

from . import families as fam
from .topology import fairness_stencils, fan_triangulate, poly_topology, split_faces

__all__ = [
    "ACCEPT",
    "COLLAPSED_MEMBER",
    "DEFAULT_WEIGHTS",
    "SPLIT_CHOICES",
    "PlanarizeOptions",
    "PlanarizeError",
    "boundary_cells_to_split",
    "corner_vertices",
    "equilibrium_matrix",
    "exact_force_densities",
    "least_distance_projection",
    "planarize",
    "planarize_once",
    "singular_faces_to_split",
    "support_plane_start",
    "target_shortfalls",
]


class PlanarizeError(ValueError):
    """Bad input to :func:`planarize` (``field`` names the offending input or parameter)."""

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field


#: weights of the families (dimensionless; all residuals are scaled to O(1), see the module doc)
DEFAULT_WEIGHTS = {
    "planarity": 1.0,      # n_f . (v_b - v_a) per face edge, in units of the mean edge length
    "unit_normal": 1.0,
    "equilibrium": 1.0,    # vertex force balance / load scale
    "auxiliary": 1.0,      # edge lengths, vector areas, areas (loads follow the geometry)
    "sign": 1.0,           # q = +-lam^2
    "glide": 10.0,         # boundary gliding, fixed supports' heights (10 x, as in GL)
    "fixed": 10.0,         # fixed vertices, polygon corners, zero members
    "closeness": 1e-2,     # energy: tangent-plane distance to the design surface
    "fairness": 1e-3,      # energy: polyline second differences
    "anchor": 1e-3,        # energy: distance to the input positions (limits tangential drift)
}


def equilibrium_matrix(V: np.ndarray, edges: np.ndarray, free: np.ndarray) -> sp.csr_matrix:
    """Matrix C (d * n_free, m) with (C q)_i = sum_e q_e (v_j - v_i) at each free vertex i."""
    V = np.asarray(V, dtype=np.float64)
    d = V.shape[1]
    n = len(V)
    rowid = np.full(n, -1, np.int64)
    rowid[free] = np.arange(int(np.sum(free)))
    E = np.asarray(edges, dtype=np.int64)
    ei, ej = np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]]
    ee = np.r_[np.arange(len(E)), np.arange(len(E))]
    k = np.asarray(free, dtype=bool)[ei]
    ei, ej, ee = ei[k], ej[k], ee[k]
    rows = (rowid[ei][:, None] * d + np.arange(d)).ravel()
    cols = np.repeat(ee, d)
    vals = (V[ej] - V[ei]).ravel()
    return sp.csr_matrix((vals, (rows, cols)), shape=(d * int(np.sum(free)), len(E)))


def damped_least_squares(C: sp.spmatrix, rhs: np.ndarray, delta: float, refine: int = 0,
                         backend: str = "auto") -> np.ndarray:
    """x minimizing |C x - rhs|^2 + delta |x|^2 by a sparse Cholesky factorization of C^T C + delta I
    (the solver's backends, :mod:`nodes.solver.linalg`). ``refine`` > 0 rounds of proximal refinement
    x += (C^T C + delta I)^-1 C^T (rhs - C x) drive x to the least-squares solution of minimal norm
    change (the damping then only regularizes the factorization)."""
    C = sp.csr_matrix(C)
    A = (C.T @ C + delta * sp.identity(C.shape[1], format="csr")).tocsc()
    be = make_backend(backend)
    be.factorize(A)
    x = be.solve(C.T @ rhs)
    for _ in range(refine):
        x = x + be.solve(C.T @ (rhs - C @ x))
    return x


def least_distance_projection(constraints, X, X_ref, metric, *, iterations: int = 8, tol: float = 1e-6,
                              damping: float = 1e-6, backend: str = "auto", line_search: bool = False,
                              max_halvings: int = 6, proximal: float = 0.0, refinements: int = 20):
    """Gauss-Newton projection onto the constraint manifold that minimizes the distance to ``X_ref``.

    Every step solves, at the current iterate X_n with phi = phi(X_n), J = J(X_n) (all families,
    rows scaled by the square roots of their weights), for y = X_{n+1} - X_ref:

        min_y  |J y - r|^2 + damping * y^T M y,    r = J (X_n - X_ref) - phi,

    i.e. (J^T J + damping M) y = J^T r (sparse Cholesky, the same pattern as a GP step), M =
    diag(``metric``) > 0. As damping -> 0 this is the least-M-norm solution y = M^-1 J^T (J M^-1
    J^T)^+ r of the linearized constraints J (X - X_n) = -phi: the point of the linearized manifold
    nearest to X_ref. The reference is the *input* X_ref, not X_n: unlike a damped Gauss-Newton step
    (damping |X - X_n|^2, as in the GP solver), the iteration does not accumulate tangential drift
    along the manifold; its fixed point is feasible (up to the damping) and satisfies the
    first-order condition of the nearest feasible point in the metric M. The metric weights what
    may change: vertices 1, the auxiliary variables (normals, force densities) much less, so that
    equilibrium is restored by the force densities wherever possible.

    ``line_search`` (off by default): the new iterate is X_n + alpha (X* - X_n), X* the solution above, with
    alpha = 1, 1/2, ... (at most ``max_halvings`` halvings) the first that lowers the weighted sum of
    squared residuals |phi|^2 (or brings the largest family RMS below ``tol``); if none does, the
    smallest step is taken. Far from the manifold (meshes that do not follow the stress field, whose
    linearized equilibrium drops the large product dq * dv) the full step overshoots: the residual
    rose from 1e-2 to ~1 in the first step and the iteration wandered (measured on the fig12 "B"
    meshes); the backtracking keeps the iterate on a descending path, but it mostly took the smallest
    steps, left the work to the GP polish and moved the pipeline meshes more (demo 5.9 -> 6.2 % L,
    shell_handle 8.1 -> 10.5 % L), hence off.

    ``proximal`` > 0 (off by default): the system above is solved by proximal-point refinement instead
    of one factorization: A' = J^T J + damping M + proximal I is factorized once per step and
    y_{j+1} = A'^-1 (J^T r + proximal y_j), j = 1 .. ``refinements``, from y_0 = X_n - X_ref, each
    iterate lowering |J y - r|^2 + damping y^T M y + proximal |y - y_j|^2; the fixed point is the
    solution above. A' is positive definite even where M is 0 or tiny (``aux_metric`` -> 0: a distance
    on the vertices only), where the single factorization of J^T J + damping M is ill-conditioned: with
    aux_metric 1e-2..1e-4 the plain iteration stalled at a largest family RMS of 6e-4..1.3e-3 on the
    shell graphs (equilibrium family) and left the rest to the GP polish (measured, docs/planarize.md
    "Measured"). In directions that J does not determine, each refinement contracts
    y towards the damped solution by the factor proximal / (damping m + proximal) per variable of
    metric m: with proximal = damping (the graphs' 1e-6) the vertices (m = 1) converge by 2^-20 in 20
    refinements, while variables of metric 0 (normals, force densities with aux_metric = 0) stay at
    their current values: a trust region where the distance does not decide.

    Stops after ``iterations`` steps or when the largest family RMS is below ``tol``. Returns
    (X, list of the largest family RMS before each step and after the last).
    """
    be = make_backend(backend)
    w = np.asarray(metric, dtype=np.float64)
    X = np.array(X, dtype=np.float64)
    X_ref = np.asarray(X_ref, dtype=np.float64)
    prox = float(proximal)
    D = sp.diags(float(damping) * w + prox, format="csr")
    hist = []

    def merit(Y):
        # (weighted sum of squares, largest family RMS) without the Jacobians' assembly into one matrix
        tot, worst = 0.0, 0.0
        for c in constraints:
            phi, _ = c.fn(Y)
            if phi.size == 0:
                continue
            tot += float(c.weight) * float(phi @ phi)
            worst = max(worst, float(np.sqrt(np.mean(phi * phi))))
        return tot, worst

    for k in range(int(iterations) + 1):
        ph, Js = [], []
        rms = 0.0
        for c in constraints:
            phi, J = c.fn(X)
            if phi.size == 0:
                continue
            rms = max(rms, float(np.sqrt(np.mean(phi * phi))))
            s = np.sqrt(float(c.weight))
            ph.append(s * phi)
            Js.append(s * sp.csr_matrix(J))
        hist.append(rms)
        if k == iterations or rms < tol or not ph:
            break
        phi_all = np.concatenate(ph)
        J = sp.vstack(Js, format="csr")
        r = J @ (X - X_ref) - phi_all
        Jt = J.T.tocsr()
        A = sp.csr_matrix(Jt @ J + D)
        be.factorize(A.T)                     # symmetric: the transpose of the CSR form is CSC
        if prox > 0:
            b = Jt @ r
            y = X - X_ref
            for _ in range(max(int(refinements), 1)):
                y = be.solve(b + prox * y)
            Xn = X_ref + y
        else:
            Xn = X_ref + be.solve(Jt @ r)
        if not np.all(np.isfinite(Xn)):
            raise FloatingPointError(f"least-distance projection: non-finite iterate at step {k + 1}")
        if line_search:
            m0 = float(phi_all @ phi_all)
            dX = Xn - X
            alpha = 1.0
            for _ in range(int(max_halvings)):
                m1, w1 = merit(X + alpha * dX)
                if m1 < m0 or w1 < tol:
                    break
                alpha *= 0.5
            Xn = X + alpha * dX
        X = Xn
    return X, hist


def exact_force_densities(V: np.ndarray, edges: np.ndarray, free: np.ndarray, load: np.ndarray, q0: np.ndarray,
                          *, sign: int = 0, zero: np.ndarray | None = None, delta: float = 1e-10,
                          refine: int = 4, max_rounds: int = 20, backend: str = "auto") -> tuple[np.ndarray, float]:
    """Force densities q that best balance ``load`` at the free vertices of the fixed geometry V.

    Vertex equilibrium is linear in q: min |C q + P| (C from :func:`equilibrium_matrix`), solved
    for the correction q - q0 by :func:`damped_least_squares` with refinement, i.e. the
    least-squares solution closest to q0. ``sign`` +1 / -1 keeps q >= 0 / q <= 0 with an active set
    (members that would change sign are set to 0 and removed; repeated). ``zero`` marks members
    forced to q = 0. Returns (q, |C q + P| / |P|).
    """
    C = equilibrium_matrix(V, edges, free)
    b = -np.asarray(load, dtype=np.float64)[free].ravel()
    m = C.shape[1]
    active = np.ones(m, bool) if zero is None else ~np.asarray(zero, dtype=bool)
    q = np.where(active, q0, 0.0).astype(np.float64)
    if sign:
        bad = sign * q < 0
        q[bad] = 0.0
        active &= ~bad
    for _ in range(max_rounds):
        cols = np.flatnonzero(active)
        Ca = C[:, cols]
        q[cols] += damped_least_squares(Ca, b - Ca @ q[cols], delta, refine=refine, backend=backend)
        if not sign:
            break
        bad = sign * q < 0
        if not np.any(bad):
            break
        q[bad] = 0.0
        active &= ~bad
    res = float(np.linalg.norm(C @ q - b) / max(np.linalg.norm(b), 1e-300))
    return q, res


def support_plane_start(V: np.ndarray, face_vertices: np.ndarray, face_offsets: np.ndarray,
                        vertex_support: np.ndarray, L: float, *, min_width: float = 0.1) -> tuple[np.ndarray, int]:
    """Starting heights for faces whose plane is fixed by their supports.

    A face with >= 4 vertices of which >= 3 are fixed supports (vertex_support 2: x, y glide along the
    boundary, z follows the boundary's height) that are not collinear (second singular value of their
    centred positions > ``min_width`` * L) can only be planar in the plane through those supports
    (or by folding: two of its vertices glide onto each other). Its other vertices start at the height
    of that plane at their x, y (mean over such faces when a vertex has several). Typical case: the
    corner cell of a regular grid on a polygon with fixed edges (three boundary vertices at z = 0, the
    fourth, inside, above them): from the input heights the Gauss-Newton projection folded these cells
    (planarity metric 0.5-1.2 % at RMS 1e-7, measured on the fig12 "B" meshes); started in the plane
    they stay quads. Only the starting point changes; the constraints are the same. Returns (V copy,
    number of vertices moved). Loops over the few candidate faces only.
    """
    V = np.array(V, dtype=np.float64)
    fv = np.asarray(face_vertices, dtype=np.int64)
    fo = np.asarray(face_offsets, dtype=np.int64)
    vs = np.asarray(vertex_support)
    deg = np.diff(fo)
    fixed = vs[fv] == 2
    nfix = np.add.reduceat(fixed.astype(np.int64), fo[:-1]) if len(fv) else np.zeros(0, np.int64)
    zsum = np.zeros(len(V))
    cnt = np.zeros(len(V))
    for f in np.flatnonzero((deg >= 4) & (nfix >= 3)):
        ids = fv[fo[f]:fo[f + 1]]
        P = V[ids[vs[ids] == 2]]
        C = P - P.mean(0)
        _, sv, Wt = np.linalg.svd(C, full_matrices=True)
        nrm = Wt[-1]
        if len(sv) < 2 or sv[1] <= min_width * L or abs(nrm[2]) < 0.5:
            continue
        other = ids[vs[ids] != 2]
        c = P.mean(0)
        zsum[other] += c[2] - (nrm[0] * (V[other, 0] - c[0]) + nrm[1] * (V[other, 1] - c[1])) / nrm[2]
        cnt[other] += 1
    k = cnt > 0
    V[k, 2] = zsum[k] / cnt[k]
    return V, int(k.sum())


def corner_vertices(V: np.ndarray, boundary_vertex: np.ndarray, polygon: np.ndarray,
                    polygon_corner: np.ndarray | None = None) -> np.ndarray:
    """Mesh vertex of each polygon vertex: from ``polygon_corner`` (polygon vertex per mesh vertex,
    -1 elsewhere) when given, else the nearest boundary vertex in the xy-plane. (npoly,) int64,
    -1 where no vertex was named."""
    P = np.asarray(polygon, dtype=np.float64)
    out = np.full(len(P), -1, np.int64)
    if polygon_corner is not None:
        pc = np.asarray(polygon_corner, dtype=np.int64)
        idx = np.flatnonzero(pc >= 0)
        out[pc[idx]] = idx
        if np.all(out >= 0):
            return out
    cand = np.flatnonzero(boundary_vertex) if np.any(boundary_vertex) else np.arange(len(V))
    d2 = ((V[cand, None, :2] - P[None]) ** 2).sum(2)
    near = cand[np.argmin(d2, axis=0)]
    return np.where(out >= 0, out, near)


#: a planarization is accepted when it meets the issue's targets: planarity (diagonal distance / mean
#: edge length) max and mean, and the free vertices' equilibrium residual relative to the total load
ACCEPT = {"planarity_max": 5e-3, "planarity_mean": 1e-3, "equilibrium_residual_rel_max": 1e-6}


#: a member is collapsed when planarization shrinks it below this fraction of the mean edge length
#: (from at least that length in the input): two vertices merged, not a structure
COLLAPSED_MEMBER = 1e-2


def _acceptance_score(info: dict, tol: float) -> float:
    """max over the accepted quantities of value / limit (and the worst family RMS / tol): <= 1 meets the
    targets numerically (collapsed members are counted separately, see :func:`planarize`)."""
    r = [info[k] / v for k, v in ACCEPT.items()]
    r.append(max((v for k, v in info["gp_rms"].items() if k in info["constraint_families"]), default=0.0) / tol)
    return float(max(r))


def target_shortfalls(info: dict, tol: float) -> list[str]:
    """What a result misses of :data:`ACCEPT`, of ``tol`` (the largest constraint family RMS) and of "no
    collapsed member", one phrase per target with its value and limit (empty when everything is met)."""
    out = [f"{k} {info[k]:.3g} > {v:g}" for k, v in ACCEPT.items() if info[k] > v]
    rms = {k: v for k, v in info.get("gp_rms", {}).items() if k in info.get("constraint_families", ())}
    if rms:
        worst = max(rms, key=rms.get)
        if rms[worst] > tol:
            out.append(f"constraint RMS of family {worst!r} {rms[worst]:.3g} > tol {tol:g}")
    nc = int(info.get("n_collapsed_members", 0))
    if nc:
        out.append(f"{nc} collapsed member(s) (< {COLLAPSED_MEMBER:g} of the mean edge length)")
    return out


SPLIT_CHOICES = ("none", "non_quads", "supported")


@dataclass(frozen=True)
class PlanarizeOptions:
    """Settings of :func:`planarize` and :func:`planarize_once` (the Planarize node's parameters).

    ``mode`` .. ``backend`` below are read by the numeric functions as ``opts.<name>``; ``weld_collapsed``
    is applied by the node (:func:`nodes.planarize.weld.weld_collapsed_members`)."""

    mode: str = option("auto", choices=("auto", "shell", "truss2d"),
                       doc="shell (vertical loads, planar panels) or truss2d (planar truss, boundary forces); "
                           "auto: truss2d when the Boundary has forces")
    panel_load_n_per_m2: float = option(500.0, unit="N/m^2", min=0.0,
                                        doc="panel self-weight per surface area (default 500 N/m^2: about 20 mm "
                                            "glass, 2500 kg/m^3 * 0.02 m * 9.81 m/s^2)")
    area_load_n_per_m2: float = option(0.0, unit="N/m^2", min=0.0,
                                       doc="further area loads (maintenance, snow) per surface area")
    member_weight_n_per_m: float = option(165.0, unit="N/m", min=0.0,
                                          doc="member self-weight per length (default 165 N/m: a nominal CHS "
                                              "114.3x6.3 steel tube, 16.8 kg/m)")
    compression_only: bool = option(False, doc="all members in compression (q = -lam^2)")
    tension_only: bool = option(False, doc="all members in tension (q = lam^2)")
    fixed_vertices: list = option([], type="array", doc="indices of vertices that keep their input position")
    iterations: int = option(0, min=0, max=1000,
                             doc="guided iterations (constraints + closeness/fairness energies) before the "
                                 "projection; stop early when no constraint improves by 5 %; off by default (with "
                                 "projection = nearest they did not reduce the movement)")
    polish_iterations: int = option(30, min=0, max=1000,
                                    doc="projection iterations (energies times polish_factor) until every "
                                        "constraint family's RMS residual is below tol")
    polish_factor: float = option(0.0, unit="1", min=0.0, max=1.0,
                                  doc="energy weights in the projection phase, relative to the guided phase")
    tol: float = option(1e-6, unit="1", min=0.0,
                        doc="RMS residual of every (scaled) constraint family at which the projection stops")
    weights: dict = option({}, type="json",
                           doc="override family weights (dimensionless, families scaled to O(1)): "
                               + ", ".join(f"{k}={v:g}" for k, v in DEFAULT_WEIGHTS.items()))
    load_model: str = option("direct", choices=("auxiliary", "direct"),
                             doc="auxiliary: edge lengths and face areas are variables (all constraints "
                                 "quadratic, as in Tang et al.); direct: loads computed from the vertices with "
                                 "their exact Jacobian (fewer variables, faster)")
    projection: str = option("nearest", choices=("nearest", "gp"),
                             doc="projection onto the constraints after the guided phase: nearest = "
                                 "least-distance Gauss-Newton projection to the INPUT vertices (force densities "
                                 "and normals cheap), then the GP polish; gp = GP polish only (damping relative to "
                                 "the last iterate; drifts along the constraint manifold, ~40 % more movement)")
    nearest_iterations: int = option(8, min=0, max=1000,
                                     doc="steps of the least-distance projection (projection = nearest)")
    aux_metric: float = option(1e-2, unit="1", min=0.0,
                               doc="weight of the normals and force densities (scaled units) relative to the "
                                   "vertices (weight 1, in units of the mean edge length) in the projection's "
                                   "distance; 0 (a distance on the vertices only) needs nearest_proximal > 0")
    nearest_proximal: float = option(0.0, unit="1", min=0.0, max=1.0,
                                     doc="off by default (0): proximal damping (scaled units) of every least-distance "
                                         "step, solved by nearest_refinements proximal-point refinements from the "
                                         "current iterate; keeps the step well-conditioned for small aux_metric")
    nearest_refinements: int = option(20, min=1, max=1000,
                                      doc="proximal refinement solves per least-distance step (nearest_proximal > 0)")
    support_metric: float = option(1.0, unit="1", min=1e-12,
                                   doc="weight of the supported vertices in the projection's distance (> 1 keeps "
                                       "them closer to their input positions)")
    split_boundary_cells: str = option("none", choices=SPLIT_CHOICES,
                                       doc="design decision, off by default: fan-triangulate boundary cells before "
                                           "planarizing (each split adds k - 3 members; the panel becomes k - 2 "
                                           "triangles): non_quads = cells with >= 5 vertices touching a support; "
                                           "supported = every cell with >= 4 vertices touching a support (the first "
                                           "row, which cannot be planar where the surface twists at a straight "
                                           "support)")
    split_singular_faces: bool = option(False,
                                        doc="design decision, off by default: also fan-triangulate the faces around "
                                            "the mesh's singular vertices (PolyMesh 'singular'; each quad adds one "
                                            "member), where the cross turns too fast for planar quads in equilibrium")
    boundary_spacing: float = option(0.0, unit="1", min=0.0, max=1.0,
                                     doc="off by default (0): every gliding boundary member keeps its orientation "
                                         "and at least this fraction of its input length along the boundary (without "
                                         "it two gliding vertices may slide onto each other: a collapsed member, "
                                         "reported as n_collapsed_members)")
    robust: bool = option(True,
                          doc="when the result misses the targets (planarity max 0.5 %, mean 0.1 %, residual 1e-6 of "
                              "the total load, or a constraint RMS >= tol), retry from other starts (guided path; "
                              "faces fixed by three supports started in their plane; line search) and keep the "
                              "first accepted result, else the best; info 'attempts' lists the tries")
    weld_collapsed: bool = option(True,
                                  doc="merge the two vertices of every member the planarization shrank to numerically "
                                      "zero length (< 1e-4 of the mean edge length; two gliding boundary vertices slid "
                                      "onto each other): the member is removed, duplicates merged, equilibrium and "
                                      "planarity re-verified (metric n_welded_members)")
    backend: str = option("auto", choices=BACKENDS,
                          doc="Cholesky backend of the solver: 'auto' (cholmod, else splu), 'cholmod', 'splu', "
                              "'banded' (docs/solver.md)")


def boundary_cells_to_split(face_vertices, face_offsets, vertex_support, which: str) -> np.ndarray:
    """Faces that ``split_boundary_cells`` = ``which`` triangulates (bool per face): "non_quads": faces
    with >= 5 vertices touching a supported vertex (vertex_support 1 or 2; QuadExtract's trimmed
    boundary cells); "supported": every face with >= 4 vertices touching a supported vertex (the first
    row along the supports); "none": no face."""
    if which not in SPLIT_CHOICES:
        raise PlanarizeError(f"split_boundary_cells must be one of {SPLIT_CHOICES}, got {which!r}",
                             "split_boundary_cells")
    fv = np.asarray(face_vertices, dtype=np.int64)
    fo = np.asarray(face_offsets, dtype=np.int64)
    deg = np.diff(fo)
    if which == "none" or vertex_support is None or len(fv) == 0:
        return np.zeros(len(deg), bool)
    vs = np.asarray(vertex_support)
    on = np.add.reduceat(((vs[fv] == 1) | (vs[fv] == 2)).astype(np.int64), fo[:-1]) > 0
    return on & (deg >= (5 if which == "non_quads" else 4))


def singular_faces_to_split(face_vertices, face_offsets, singular) -> np.ndarray:
    """Faces with >= 4 vertices that have a vertex flagged ``singular`` (bool per vertex: QuadExtract's
    PolyMesh field, the interior vertex nearest to a field singularity): the faces around the singular
    vertices, which ``split_singular_faces`` fan-triangulates (bool per face)."""
    fv = np.asarray(face_vertices, dtype=np.int64)
    fo = np.asarray(face_offsets, dtype=np.int64)
    deg = np.diff(fo)
    if singular is None or len(fv) == 0:
        return np.zeros(len(deg), bool)
    sing = np.asarray(singular, dtype=bool)
    return (np.add.reduceat(sing[fv].astype(np.int64), fo[:-1]) > 0) & (deg >= 4)


def planarize(V, face_vertices, face_offsets, *, boundary_vertex=None, vertex_support=None, polygon=None,
              polygon_z=None, polygon_forces=None, polygon_corner=None, design_V=None, design_F=None, singular=None,
              opts: PlanarizeOptions = PlanarizeOptions(), progress=None, support_plane: bool = False,
              **internal) -> dict:
    """Make the faces of a polygon mesh planar and put its members into equilibrium (module doc);
    see :func:`planarize_once` for the mesh and boundary data and the result, :class:`PlanarizeOptions`
    for the settings ``opts``. ``support_plane`` (the first try's start) and the further ``internal``
    keyword arguments (eps, glide, init_damp, nearest_tol) go to :func:`planarize_once`.

    ``opts.robust`` (default): when the result misses :data:`ACCEPT` (or a constraint family's RMS >= tol, or
    a member collapsed to < :data:`COLLAPSED_MEMBER` of the mean edge length: two gliding boundary
    vertices slid onto each other), further starts are tried, in order: the guided path of Tang et
    al. (``projection="gp"``, 10 guided iterations) from the input; the least-distance projection and
    then the guided path from the support-plane start (:func:`support_plane_start`); the least-distance
    projection with line search from the support-plane start and from the input. Returned: the first
    accepted try (targets met, no collapsed member), else the first try that meets the targets with
    collapsed members (reported in ``info["n_collapsed_members"]``), else the one with the smallest
    score (largest ratio value / limit). ``info["attempts"]`` lists every try (path, score, collapsed
    members), ``info["attempt_used"]`` the one returned. Meshes from the optimized pipeline are accepted at
    the first try (unchanged results); the cascade is for meshes that do not follow the stress field (fig12's
    "B" meshes), where the projection can converge to folded faces (two vertices gliding onto each other) or stall.

    ``split_boundary_cells`` (default "none"; a design decision: every split adds k - 3 members and
    turns one panel into k - 2 triangular panels, whose weight is lumped to their own corners):
    "non_quads" or "supported" (see :func:`boundary_cells_to_split`) fan-triangulates those faces
    (:func:`nodes.planarize.topology.split_faces`) before the planarization; the returned faces are
    the split ones. Why it matters: along a supported straight boundary at constant height the
    boundary direction t is asymptotic (s_tt = 0), so where the surface twists there (s_tn != 0) no
    transversal direction is conjugate to it and a first-row quad with an edge on the support cannot
    be planar without changing the surface (docs/planarize.md, "Mesh movement").

    ``split_singular_faces`` (default False; the same kind of design decision) also fan-triangulates the
    faces around the vertices flagged in ``singular`` (bool per vertex, QuadExtract's ``singular``; see
    :func:`singular_faces_to_split`). Measured on the shell graphs (docs/planarize.md "Design options:
    triangulated cells"): the movement concentrates at the singular vertices and their first ring (7-13 % of
    L); freeing the singular vertex's position barely lowers the others' movement, triangulating the
    faces around it halves the mean: the obstruction is the planarity of those faces (near the
    singularity the cross turns by a quarter turn within one ring).
    """
    misplaced = sorted(set(internal) & {f.name for f in dataclasses.fields(PlanarizeOptions)})
    if misplaced:
        raise TypeError(f"planarize: {', '.join(misplaced)} are settings: pass opts=PlanarizeOptions(...)")
    tol = float(opts.tol)
    n_split = 0
    sel = np.zeros(len(face_offsets) - 1, bool)
    if opts.split_boundary_cells != "none":
        sel |= boundary_cells_to_split(face_vertices, face_offsets, vertex_support, opts.split_boundary_cells)
    n_sing_faces = 0
    if opts.split_singular_faces:
        if singular is not None and len(singular) != len(V):
            raise PlanarizeError(f"singular has {len(singular)} entries for {len(V)} vertices", "mesh")
        ss = singular_faces_to_split(face_vertices, face_offsets, singular)
        n_sing_faces = int((ss & ~sel).sum())
        sel |= ss
    if sel.any():
        face_vertices, face_offsets, n_split = split_faces(V, face_vertices, face_offsets, sel)
    data = {"boundary_vertex": boundary_vertex, "vertex_support": vertex_support, "polygon": polygon,
            "polygon_z": polygon_z, "polygon_forces": polygon_forces, "polygon_corner": polygon_corner,
            "design_V": design_V, "design_F": design_F}
    its = int(opts.iterations)
    first = (opts.projection, bool(support_plane), its)
    tries = [first]
    if opts.robust:
        for c in (("gp", False, max(its, 10)), ("nearest", True, its), ("gp", True, max(its, 10)),
                  ("nearest-ls", True, its), ("nearest-ls", False, its)):
            if c[:2] != first[:2]:
                tries.append(c)
    outs, log = [], []
    for proj, plane, its in tries:
        out = planarize_once(V, face_vertices, face_offsets, **data,
                             opts=dataclasses.replace(opts, projection=proj.split("-")[0], iterations=its),
                             support_plane=plane, fallback=not opts.robust, line_search=proj.endswith("-ls"),
                             progress=progress, **internal)
        score = _acceptance_score(out["info"], tol)
        nc = int(out["info"]["n_collapsed_members"])
        outs.append(out)
        log.append({"projection": proj, "support_plane": plane, "iterations": its, "score": score,
                    "n_collapsed_members": nc, "time_s": out["info"]["time_s"]})
        if score <= 1.0 and nc == 0:
            break
    # the first accepted try (targets met, no collapsed member); else the first that meets the targets
    # numerically (collapsed members reported); else the smallest score
    ok = [i for i, a in enumerate(log) if a["score"] <= 1.0 and a["n_collapsed_members"] == 0]
    num = [i for i, a in enumerate(log) if a["score"] <= 1.0]
    pick = ok[0] if ok else (num[0] if num else int(np.argmin([a["score"] for a in log])))
    best = outs[pick]
    best["info"]["attempts"] = log
    best["info"]["attempt_used"] = pick + 1
    best["info"]["n_split_faces"] = int(n_split)
    best["info"]["split_boundary_cells"] = opts.split_boundary_cells
    best["info"]["n_split_singular_faces"] = n_sing_faces
    best["info"]["accepted"] = bool(ok)
    best["info"]["meets_targets"] = bool(num)
    best["info"]["time_total_s"] = float(sum(a["time_s"] for a in log))
    if len(log) > 1:
        best["info"]["projection"] = f"{best['info']['projection']} (attempt {pick + 1})"
    return best


# --- the stages of planarize_once ------------------------------------------------------------------
# planarize_once runs, in order: options -> mesh -> loads and scales -> variables -> constraint
# families -> energies -> projection (guided phase, least-distance projection, GP polish) -> exact
# force densities -> verification and report. Each stage below is one of these steps.


@dataclass(frozen=True)
class _Mesh:
    """The input mesh in the problem's terms (stage "mesh")."""

    V: np.ndarray             # (n,3) m, the input positions
    top: object               # nodes.planarize.topology.PolyTopology
    E: np.ndarray             # (m,2) members (the mesh edges)
    bnd: np.ndarray           # (n,) bool, boundary vertices
    vs: np.ndarray            # (n,) int8 support codes (nodes.records; -1 inside)
    mode: str                 # "shell" or "truss2d"
    d: int                    # 3 (shell) or 2 (truss2d): coordinates that are variables
    L: float                  # mean edge length, m (the length unit of the problem)
    poly: np.ndarray | None   # (k,2) m, the boundary polygon
    corners: np.ndarray       # mesh vertex of each polygon corner

    @property
    def n(self) -> int:
        return len(self.V)

    @property
    def m(self) -> int:
        return len(self.E)


@dataclass(frozen=True)
class _Loads:
    """Supports, loads and the scales of the problem (stage "loads")."""

    supported: np.ndarray     # (n,) bool
    free: np.ndarray          # (n,) bool, the vertices whose equilibrium is a constraint
    Pgeo: np.ndarray          # (n,3) N, loads at the input geometry
    P_ext: np.ndarray         # (n,d) N, loads that do not follow the geometry (truss2d boundary forces)
    P_scale: float            # N, the load unit
    q_scale: float            # N/m per unit of the q block
    mu: float                 # member weight in scaled units
    p_area: float             # face load in scaled units
    zero: np.ndarray          # (m,) bool, members between two supports (q = 0)
    q0: np.ndarray            # (m,) initial force densities in units q_scale


@dataclass(frozen=True)
class _Unknowns:
    """The variable vector of the guided projection and its start (stage "variables")."""

    var: Variables
    iV: np.ndarray            # (n,d) indices of the vertex block
    Vn: np.ndarray            # (n,d) start positions / L
    X0: np.ndarray            # (N,) start
    f4: np.ndarray            # faces with >= 4 corners (planarity constraints; shell mode)
    aux: bool                 # load_model "auxiliary"
    sign: int                 # +1 tension only, -1 compression only, 0 both
    n_plane_start: int        # vertices moved by the support-plane start
    sp_E: np.ndarray          # (k,2) gliding boundary members with a spacing constraint
    sp_t: np.ndarray | None   # (k,2) their input orientation
    sp_gap: np.ndarray | None  # (k,) their minimal length along it (scaled)

    @property
    def N(self) -> int:
        return self.var.size


class _Projection(NamedTuple):
    X: np.ndarray
    r1: object                # guided phase result (nodes.solver.solve)
    r2: object                # polish result, None without polish
    nearest_hist: list
    worst: float              # largest family RMS at the end
    used: str                 # the path taken ("nearest", "gp", "gp (fallback)")


class _Forces(NamedTuple):
    Vout: np.ndarray          # (n,3) m
    load: np.ndarray          # (n,3) N at the final geometry
    q: np.ndarray             # (m,) N/m
    lengths: np.ndarray       # (m,) m
    axial: np.ndarray         # (m,) N
    lin_res: float            # relative residual of the exact force-density solve


def _merged_weights(weights: dict | None) -> dict:
    """DEFAULT_WEIGHTS updated by the user's ``weights`` (unknown names are an error)."""
    w = dict(DEFAULT_WEIGHTS)
    if weights:
        unknown = set(weights) - set(w)
        if unknown:
            raise PlanarizeError(f"unknown weights {sorted(unknown)}; known: {sorted(w)}", "weights")
        w.update({k: float(v) for k, v in weights.items()})
    return w


def _check_projection_options(opts: PlanarizeOptions):
    aux_metric, nearest_proximal, support_metric = opts.aux_metric, opts.nearest_proximal, opts.support_metric
    if not (aux_metric > 0 or nearest_proximal > 0):
        raise PlanarizeError("aux_metric = 0 needs nearest_proximal > 0 (the projection's system is singular "
                             "otherwise)", "aux_metric")
    if aux_metric < 0 or nearest_proximal < 0 or support_metric <= 0:
        raise PlanarizeError("aux_metric and nearest_proximal must be >= 0, support_metric > 0", "aux_metric")
    if opts.compression_only and opts.tension_only:
        raise PlanarizeError("compression_only and tension_only exclude each other", "compression_only")


def _mesh_stage(V, face_vertices, face_offsets, boundary_vertex, vertex_support, polygon, polygon_forces,
                polygon_corner, mode) -> _Mesh:
    """The input mesh: topology, boundary vertices, supports, mode, length unit L, polygon corners."""
    V = np.asarray(V, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] not in (2, 3):
        raise PlanarizeError(f"V must be (n,3), got {V.shape}", "mesh")
    if V.shape[1] == 2:
        V = np.c_[V, np.zeros(len(V))]
    n = len(V)
    top = poly_topology(face_vertices, face_offsets, n)
    used = np.zeros(n, bool)
    used[top.face_vertices] = True
    if not used.all():
        raise PlanarizeError(f"{int((~used).sum())} vertices belong to no face; compact the mesh first", "mesh")
    E = top.edges
    bnd = np.zeros(n, bool)
    bnd[E[top.edge_faces == 1].ravel()] = True
    if boundary_vertex is not None:
        bnd |= np.asarray(boundary_vertex, dtype=bool)
    vs = np.full(n, -1, np.int8) if vertex_support is None else np.asarray(vertex_support, dtype=np.int8)
    has_forces = polygon_forces is not None and np.any(np.asarray(polygon_forces) != 0)
    if mode == "auto":
        mode = "truss2d" if has_forces else "shell"
    if mode not in ("shell", "truss2d"):
        raise PlanarizeError(f"mode must be 'auto', 'shell' or 'truss2d', got {mode!r}", "mode")
    d = 3 if mode == "shell" else 2
    L = float(np.mean(np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)))
    if not L > 0:
        raise PlanarizeError("degenerate mesh: zero mean edge length", "mesh")
    poly = None if polygon is None else np.asarray(polygon, dtype=np.float64)
    corners = np.zeros(0, np.int64)
    if poly is not None:
        corners = corner_vertices(V, bnd, poly, polygon_corner)
    return _Mesh(V, top, E, bnd, vs, mode, d, L, poly, corners)


def _load_scale(Pgeo: np.ndarray, free: np.ndarray, mode: str) -> float:
    """The load unit P (N): the mean free-vertex load in shells, the mean |boundary force| in 2D."""
    Pmag = np.linalg.norm(Pgeo, axis=1)
    P_scale = float(Pmag[free].mean()) if Pmag[free].max() > 0 else 1.0
    if mode == "truss2d":
        if not np.any(Pmag > 0):
            raise PlanarizeError("truss2d mode needs non-zero boundary forces", "boundary")
        P_scale = float(Pmag[Pmag > 0].mean())
    return P_scale


def _load_stage(mesh: _Mesh, polygon_forces, face_load: float, member_weight: float, init_damp: float,
                backend: str) -> _Loads:
    """Supports and loads (``face_load`` N/m^2, ``member_weight`` N/m lumped to the vertices in -z in shell
    mode; the polygon forces at the corners in truss2d mode), the load unit and the initial q."""
    V, E, n, d, L = mesh.V, mesh.E, mesh.n, mesh.d, mesh.L
    if mesh.mode == "shell":
        supported = (mesh.vs == 1) | (mesh.vs == 2)
        Pgeo = chk.lumped_loads(V, mesh.top.face_vertices, mesh.top.face_offsets, E, face_load, member_weight)
        P_ext = np.zeros((n, 3))
    else:
        if mesh.poly is None or polygon_forces is None:
            raise PlanarizeError("truss2d mode needs the Boundary's polygon and forces", "boundary")
        supported = np.zeros(n, bool)
        P_ext = np.zeros((n, 2))
        np.add.at(P_ext, mesh.corners, np.asarray(polygon_forces, dtype=np.float64))
        Pgeo = np.c_[P_ext, np.zeros(n)]
    free = ~supported
    if not free.any():
        raise PlanarizeError("every vertex is supported: nothing to balance", "mesh")
    P_scale = _load_scale(Pgeo, free, mesh.mode)
    # initial q: least squares at the input geometry (GL lsqr_force_densities), in units P_scale / L
    zero = supported[E[:, 0]] & supported[E[:, 1]]      # members between two supports: q = 0
    keep = np.flatnonzero(~zero)
    C0 = equilibrium_matrix(V[:, :d] / L, E, free)
    b0 = -(Pgeo[:, :d] / P_scale)[free].ravel()
    q0 = np.zeros(mesh.m)
    q0[keep] = damped_least_squares(C0[:, keep], b0, init_damp ** 2, backend=backend)
    # rescale so that the force densities are O(1): the load unit becomes the typical member force
    # (shallow shells carry loads with member forces >> vertex loads; with q ~ 1 the step balances
    # changes of q and of the geometry instead of moving vertices to fix equilibrium)
    q_typ = float(np.sqrt(np.mean(q0[keep] ** 2))) if len(keep) else 0.0
    if q_typ > 1.0:
        P_scale *= q_typ
        q0 /= q_typ
    shell = mesh.mode == "shell"
    mu = member_weight * L / P_scale if shell else 0.0
    p_area = face_load * L * L / P_scale if shell else 0.0
    return _Loads(supported, free, Pgeo, P_ext, P_scale, P_scale / L, mu, p_area, zero, q0)


def _valid_vertices(fixed_vertices, n: int) -> np.ndarray:
    return np.asarray([int(v) for v in fixed_vertices if 0 <= int(v) < n], dtype=np.int64)


def _spacing_members(mesh: _Mesh, Vn: np.ndarray, glide: bool, boundary_spacing: float, fixed_vertices):
    """Boundary members that glide (not both ends fixed in x, y): they keep their orientation and
    ``boundary_spacing`` x their input length along the boundary (spacing family). Returns the members,
    their unit directions, the minimal lengths and the start of the slack variables mu."""
    sp_E = np.zeros((0, 2), np.int64)
    if mesh.poly is None or not glide or not boundary_spacing > 0:
        return sp_E, None, None, None
    E, bnd, corners = mesh.E, mesh.bnd, mesh.corners
    xy_fixed = np.zeros(mesh.n, bool)
    xy_fixed[corners[corners >= 0]] = True
    xy_fixed[_valid_vertices(fixed_vertices, mesh.n)] = True
    be = E[(mesh.top.edge_faces == 1) & bnd[E[:, 0]] & bnd[E[:, 1]]]
    be = be[~(xy_fixed[be[:, 0]] & xy_fixed[be[:, 1]])]
    dxy = Vn[be[:, 1], :2] - Vn[be[:, 0], :2]
    lxy = np.linalg.norm(dxy, axis=1)
    ok = lxy > 0
    sp_E, sp_t, sp_gap = be[ok], dxy[ok] / lxy[ok, None], float(boundary_spacing) * lxy[ok]
    return sp_E, sp_t, sp_gap, np.sqrt(np.maximum(lxy[ok] - sp_gap, 0.0))


def _variable_stage(mesh: _Mesh, loads: _Loads, *, support_plane: bool, glide: bool, polygon_z, fixed_vertices,
                    load_model: str, sign: int, boundary_spacing: float) -> _Unknowns:
    """The variables (positions / L, face normals, q, auxiliaries, sign and spacing slacks) and their start
    (the input, or the support-plane start)."""
    V, top, E, n, d, L = mesh.V, mesh.top, mesh.E, mesh.n, mesh.d, mesh.L
    n_plane_start = 0
    Vstart = V
    if support_plane and mesh.mode == "shell" and glide and polygon_z is not None:
        Vstart, n_plane_start = support_plane_start(V, top.face_vertices, top.face_offsets, mesh.vs, L)
        keep_in = _valid_vertices(fixed_vertices, n)
        Vstart[keep_in] = V[keep_in]                          # user-fixed vertices keep their input position
    Vn = Vstart[:, :d] / L
    var = Variables()
    var.add("V", Vn)
    iV = var.indices("V")
    f4 = np.flatnonzero(top.deg >= 4) if mesh.mode == "shell" else np.zeros(0, np.int64)
    cv, cf = top.face_vertices, top.corner_face
    Pc = Vstart[cv] / L
    vec_area = np.zeros((top.nf, 3))
    np.add.at(vec_area, cf, 0.5 * np.cross(Pc, Pc[top.corner_next]))
    area = np.linalg.norm(vec_area, axis=1)
    if len(f4):
        var.add("n", vec_area[f4] / np.maximum(area[f4], 1e-300)[:, None])
    var.add("q", np.zeros(mesh.m))
    if load_model not in ("auxiliary", "direct"):
        raise PlanarizeError(f"load_model must be 'auxiliary' or 'direct', got {load_model!r}", "load_model")
    aux = load_model == "auxiliary"
    if loads.mu != 0.0 and aux:
        var.add("l", np.linalg.norm(Vn[E[:, 1]] - Vn[E[:, 0]], axis=1))
    if loads.p_area != 0.0 and aux:
        var.add("A", vec_area)
        var.add("a", area)
    if sign:
        var.add("lam", np.zeros(mesh.m))
    sp_E, sp_t, sp_gap, mu0 = _spacing_members(mesh, Vn, glide, boundary_spacing, fixed_vertices)
    if len(sp_E):
        var.add("mu", mu0)
    q0 = np.where(sign * loads.q0 > 0, loads.q0, 0.0) if sign else loads.q0
    X0 = var.x0
    X0[var["q"]] = q0
    if sign:
        X0[var["lam"]] = np.sqrt(np.abs(q0))
    return _Unknowns(var, iV, Vn, X0, f4, aux, sign, n_plane_start, sp_E, sp_t, sp_gap)


def _shape_constraints(mesh: _Mesh, loads: _Loads, unk: _Unknowns, w: dict) -> list[Constraint]:
    """Planarity and unit normals, the auxiliary load variables, vertex equilibrium, the sign of q."""
    top, E, N, iV, var, f4 = mesh.top, mesh.E, unk.N, unk.iV, unk.var, unk.f4
    cv, cf = top.face_vertices, top.corner_face
    mu, p_area, aux = loads.mu, loads.p_area, unk.aux
    cons: list[Constraint] = []
    if len(f4):
        he = np.flatnonzero(np.isin(cf, f4))
        fpos = np.searchsorted(f4, cf[he])
        iN = var.indices("n")
        cons.append(Constraint("planarity", fam.planarity_family(iV, iN, cv[he], cv[top.corner_next[he]], fpos, N),
                               w["planarity"]))
        cons.append(Constraint("unit_normal", fam.unit_normal_family(iN, N), w["unit_normal"]))
    il = ia = None
    if mu != 0.0 and aux:
        il = var.indices("l")
        cons.append(Constraint("edge_length", fam.edge_length_family(iV, il, E, N), w["auxiliary"]))
    if p_area != 0.0 and aux:
        iA, ia = var.indices("A"), var.indices("a")
        cons.append(Constraint("vector_area", fam.vector_area_family(iV, iA, cv, cf, top.corner_next,
                                                                     top.corner_prev, N), w["auxiliary"]))
        cons.append(Constraint("area", fam.area_family(iA, ia, N), w["auxiliary"]))
    iq = var.indices("q")
    extra = None
    if not aux and mesh.d == 3 and (mu != 0.0 or p_area != 0.0):
        extra = fam.direct_load_family(iV, E, loads.free, N, mu=mu, p_area=p_area, corner_vertex=cv, corner_face=cf,
                                       corner_next=top.corner_next, corner_prev=top.corner_prev, deg=top.deg)
    cons.append(Constraint("equilibrium", fam.equilibrium_family(
        iV, iq, E, loads.free, loads.P_ext / loads.P_scale, N, il=il, mu=mu if aux else 0.0, ia=ia,
        p_area=p_area if aux else 0.0, corner_vertex=cv, corner_face=cf, deg=top.deg, extra=extra),
        w["equilibrium"]))
    if unk.sign:
        cons.append(Constraint("sign", fam.sign_family(iq, var.indices("lam"), float(unk.sign), N), w["sign"]))
    return cons


def _fixed_constraint(mesh: _Mesh, loads: _Loads, unk: _Unknowns, fixed_vertices, glide: bool, w: dict):
    """The "fixed" family: user-fixed vertices (all coordinates, at their input), polygon corners (x, y;
    z too for fixed supports), q = 0 between two supports, and in truss2d mode without fixed vertices the
    rigid-body modes. Returns (the constraint or None, the user-fixed vertices)."""
    n, d, corners, iV, Vn = mesh.n, mesh.d, mesh.corners, unk.iV, unk.Vn
    fixed_idx, fixed_val = [], []
    fv_user = np.asarray(list(fixed_vertices), dtype=np.int64)
    if len(fv_user) and (fv_user.min() < 0 or fv_user.max() >= n):
        raise PlanarizeError(f"fixed_vertices must be vertex indices in [0, {n})", "fixed_vertices")
    if len(fv_user):
        fixed_idx.append(iV[fv_user].ravel())
        fixed_val.append((mesh.V[fv_user, :d] / mesh.L).ravel())      # the input, not the support-plane start
    if len(corners) and glide:
        cu = np.unique(corners)
        fixed_idx.append(iV[cu, :2].ravel())
        fixed_val.append(Vn[cu, :2].ravel())
        if d == 3:
            cz = cu[mesh.vs[cu] == 2]
            fixed_idx.append(iV[cz, 2])
            fixed_val.append(Vn[cz, 2])
    if np.any(loads.zero):
        fixed_idx.append(unk.var.indices("q")[loads.zero])
        fixed_val.append(np.zeros(int(loads.zero.sum())))
    if mesh.mode == "truss2d" and not (len(corners) and glide) and len(fv_user) == 0:
        # rigid-body modes of the geometry: pin vertex 0 (translations) and, at the vertex farthest
        # from it, the coordinate that a rotation about vertex 0 changes most
        far = int(np.argmax(np.linalg.norm(Vn - Vn[0], axis=1)))
        c = 1 if abs(Vn[far, 0] - Vn[0, 0]) >= abs(Vn[far, 1] - Vn[0, 1]) else 0
        fixed_idx += [iV[0], iV[far, c:c + 1]]
        fixed_val += [Vn[0], Vn[far, c:c + 1]]
    if not fixed_idx:
        return None, fv_user
    idx = np.concatenate(fixed_idx)
    val = np.concatenate(fixed_val)
    idx, first = np.unique(idx, return_index=True)
    return Constraint("fixed", fam.fixed_family(idx, val[first], unk.N), w["fixed"]), fv_user


def _boundary_constraints(mesh: _Mesh, unk: _Unknowns, fv_user: np.ndarray, glide: bool, polygon_z,
                          w: dict) -> list[Constraint]:
    """Boundary gliding along the polygon (heights of fixed supports too) and the spacing of gliding
    boundary members."""
    cons: list[Constraint] = []
    if mesh.poly is not None and glide:
        cset = set(mesh.corners.tolist()) | set(fv_user.tolist())
        gv = np.array([v for v in np.flatnonzero(mesh.bnd) if v not in cset], dtype=np.int64)
        if len(gv):
            hv = gv[mesh.vs[gv] == 2] if (mesh.d == 3 and polygon_z is not None) else None
            z = None if polygon_z is None else np.asarray(polygon_z, dtype=np.float64) / mesh.L
            cons.append(Constraint("glide", fam.glide_family(unk.iV, gv, mesh.poly / mesh.L, unk.N, heights=z,
                                                             height_verts=hv), w["glide"]))
    if len(unk.sp_E):
        cons.append(Constraint("spacing", fam.spacing_family(unk.iV, unk.sp_E, unk.sp_t, unk.sp_gap,
                                                             unk.var.indices("mu"), unk.N), w["glide"]))
    return cons


def _energy_terms(mesh: _Mesh, unk: _Unknowns, fv_user: np.ndarray, w: dict, design_V, design_F) -> list:
    """The guiding energies (name, function, weight): polyline fairness, anchor to the start, closeness to
    the design surface (shell mode; default: the input mesh)."""
    n, d, L, N, Vn, corners = mesh.n, mesh.d, mesh.L, unk.N, unk.Vn, mesh.corners
    excl = np.unique(np.r_[corners, fv_user]) if len(corners) or len(fv_user) else np.zeros(0, np.int64)
    S = fairness_stencils(mesh.top, Vn, mesh.bnd, excl)
    Kf = sp.kron(S, sp.identity(d), format="csr")          # row-major V block: index v*d + c
    Kf = sp.hstack([Kf, sp.csr_matrix((Kf.shape[0], N - Kf.shape[1]))], format="csr")
    ens = [("fairness", fam.linear_energy(Kf, np.zeros(Kf.shape[0])), w["fairness"])]
    Ka = sp.hstack([sp.identity(n * d, format="csr"), sp.csr_matrix((n * d, N - n * d))], format="csr")
    ens.append(("anchor", fam.linear_energy(Ka, Vn.ravel()), w["anchor"]))
    if d == 3:
        if design_V is not None and design_F is not None:
            RV, RF = np.asarray(design_V, dtype=np.float64) / L, np.asarray(design_F, dtype=np.int64)
        else:
            RV, RF = mesh.V / L, fan_triangulate(mesh.top)
        ens.append(("closeness", fam.closeness_energy(unk.iV, np.arange(n), RV, RF, N), w["closeness"]))
    return ens


def _weighted_energies(ens: list, factor: float) -> list[Energy]:
    return [Energy(name, fn, weight * factor) for name, fn, weight in ens if weight > 0]


def _phase_progress(progress, phase: str):
    if progress is None:
        return None
    return lambda k, info: progress(f"{phase} iteration {k}", **{f"rms_{a}": b for a, b in info["rms"].items()})


def _stall_callback(cnames: list[str]):
    def stall(k, X, history):
        # phase 1: stop once the guided iteration has settled (no family improves by 5 %)
        if k < 2:
            return True
        return not all(history[c][-1] > 0.95 * history[c][-2] for c in cnames)
    return stall


def _feasible_callback(cnames: list[str], tol: float):
    def feasible(k, X, history):
        # phase 2: stop once every constraint family's RMS residual is below tol
        return not all(history[c][-1] < tol for c in cnames)
    return feasible


def _projection_stage(unk: _Unknowns, cons: list[Constraint], ens: list, supported: np.ndarray,
                      opts: PlanarizeOptions, *, fallback: bool, eps: float, progress, nearest_tol: float,
                      line_search: bool) -> _Projection:
    """Guided phase, least-distance projection to the input, GP polish (module doc, steps 1-2); with
    ``fallback``, the guided path of Tang et al. when the least-distance path misses tol."""
    var, iV, X0, N = unk.var, unk.iV, unk.X0, unk.N
    cnames = [c.name for c in cons]
    projection, iterations, tol, backend = opts.projection, opts.iterations, opts.tol, opts.backend
    polish_iterations, nearest_iterations = opts.polish_iterations, opts.nearest_iterations
    pf = float(opts.polish_factor)
    if projection not in ("nearest", "gp"):
        raise PlanarizeError(f"projection must be 'nearest' or 'gp', got {projection!r}", "projection")

    def phases(proj: str, guided_iterations: int):
        r1 = solve(var, cons, _weighted_energies(ens, 1.0), X0=X0, max_iter=int(guided_iterations), tol=tol,
                   eps=eps, backend=backend, callback=_stall_callback(cnames),
                   progress=_phase_progress(progress, "planarize"))
        X = r1.X
        nearest_hist: list[float] = []
        if proj == "nearest" and nearest_iterations > 0:
            # least-distance projection to the INPUT (vertices weight 1, supported vertices
            # support_metric, normals / force densities / auxiliaries aux_metric), then the GP polish
            metric = np.full(N, float(opts.aux_metric))
            metric[iV.ravel()] = 1.0
            metric[iV[supported].ravel()] = float(opts.support_metric)
            X, nearest_hist = least_distance_projection(cons, X, X0, metric, iterations=int(nearest_iterations),
                                                        tol=max(float(nearest_tol), float(tol)), backend=backend,
                                                        line_search=line_search, proximal=float(opts.nearest_proximal),
                                                        refinements=int(opts.nearest_refinements))
            if progress is not None:
                progress("least-distance projection", rms_max=nearest_hist[-1])
        r2 = None
        if polish_iterations > 0:
            r2 = solve(var, cons, _weighted_energies(ens, pf), X0=X, max_iter=int(polish_iterations), tol=tol,
                       eps=eps, backend=backend, callback=_feasible_callback(cnames, tol),
                       progress=_phase_progress(progress, "polish"))
            X = r2.X
        worst = max(((r2 or r1).rms[c] for c in cnames), default=0.0)
        return X, r1, r2, nearest_hist, worst

    out = _Projection(*phases(projection, iterations), projection)
    if fallback and projection == "nearest" and out.worst >= tol:
        # the least-distance path did not reach the constraints (hard meshes): fall back to the guided
        # path of Tang et al. from the input and keep whichever ends closer to feasible
        alt = phases("gp", max(int(iterations), 10))
        if alt[4] < out.worst:
            out = _Projection(*alt, "gp (fallback)")
    return out


def _force_stage(mesh: _Mesh, loads: _Loads, unk: _Unknowns, X: np.ndarray, face_load: float,
                 member_weight: float, sign: int, backend: str) -> _Forces:
    """Exact force densities at the final geometry (module doc, step 3)."""
    n, d, L, E, top = mesh.n, mesh.d, mesh.L, mesh.E, mesh.top
    Vout_n = unk.var.unpack(X, "V")
    Vout = np.zeros((n, 3))
    Vout[:, :d] = Vout_n * L
    if mesh.mode == "shell":
        load = chk.lumped_loads(Vout, top.face_vertices, top.face_offsets, E, face_load, member_weight)
    else:
        load = loads.Pgeo.copy()
    q_gp = X[unk.var["q"]].copy()
    q_hat, lin_res = exact_force_densities(Vout_n, E, loads.free, load[:, :d] / loads.P_scale, q_gp, sign=sign,
                                           zero=loads.zero, backend=backend)
    q = q_hat * loads.q_scale
    lengths = np.linalg.norm(Vout[E[:, 1]] - Vout[E[:, 0]], axis=1)
    return _Forces(Vout, load, q, lengths, q * lengths, lin_res)


def _merged_history(r1, r2) -> dict:
    hist = {k: list(v) for k, v in r1.history.items()}
    if r2 is not None:
        for k, v in r2.history.items():
            hist[k] = hist.get(k, []) + list(v[1:])
    return hist


def _result_stage(mesh: _Mesh, loads: _Loads, unk: _Unknowns, pr: _Projection, f: _Forces, cnames: list[str], *,
                  tol: float, t0: float, t_gp: float) -> dict:
    """Verification with the independent code of :mod:`nodes.planarize_check` (module doc, step 4) and the
    result dict of :func:`planarize_once`."""
    V, top, E, n, m, L = mesh.V, mesh.top, mesh.E, mesh.n, mesh.m, mesh.L
    supported, free, axial, lengths = loads.supported, loads.free, f.axial, f.lengths
    R = chk.equilibrium_residuals(f.Vout, E, axial, f.load)
    res = np.linalg.norm(R, axis=1)
    reaction = np.where(supported[:, None], -R, 0.0)
    res_free = np.where(free, res, 0.0)
    total_load = float(np.linalg.norm(f.load, axis=1).sum())
    shell = mesh.mode == "shell"
    plan = chk.face_planarity(f.Vout, top.face_vertices, top.face_offsets) if shell else np.zeros(top.nf)
    plan_in = chk.face_planarity(V, top.face_vertices, top.face_offsets) if shell else np.zeros(top.nf)
    pl = plan[top.deg >= 4]
    move = np.linalg.norm(f.Vout - V, axis=1)
    l_in = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    n_collapsed = int(np.sum((lengths < COLLAPSED_MEMBER * L) & (l_in >= COLLAPSED_MEMBER * L)))
    r1, r2 = pr.r1, pr.r2
    info = {
        "mode": mesh.mode,
        "n_vertices": n, "n_faces": int(top.nf), "n_members": m, "n_quads": int(np.sum(top.deg == 4)),
        "n_non_quads": int(np.sum(top.deg != 4)), "n_free": int(free.sum()), "n_variables": int(unk.N),
        "planarity_max": float(pl.max()) if len(pl) else 0.0,
        "planarity_mean": float(pl.mean()) if len(pl) else 0.0,
        "planarity_input_max": float(plan_in[top.deg >= 4].max()) if len(pl) else 0.0,
        "equilibrium_residual_max_n": float(res_free.max()),
        "equilibrium_residual_rel_max": float(res_free.max() / total_load) if total_load > 0 else 0.0,
        "total_load_n": total_load,
        "exact_step_relative_residual": f.lin_res,
        "mean_movement_m": float(move.mean()), "max_movement_m": float(move.max()),
        "mean_movement_rel": float(move.mean() / L), "mean_edge_length_m": L,
        "iterations": int(r1.iterations + (r2.iterations if r2 else 0)),
        "projection": pr.used, "nearest_iterations": max(len(pr.nearest_hist) - 1, 0),
        "n_support_plane_start": unk.n_plane_start,
        "n_spacing_members": len(unk.sp_E),
        "n_collapsed_members": n_collapsed,
        "min_member_length_rel": float(lengths.min() / L) if m else 0.0,
        "constraint_families": list(cnames),
        "nearest_rms_history": [float(v) for v in pr.nearest_hist],
        "mean_movement_supported_m": float(move[supported].mean()) if supported.any() else 0.0,
        "mean_movement_free_m": float(move[free].mean()),
        "gp_converged": bool(all(v < tol for k, v in (r2 or r1).rms.items() if k in cnames)),
        "gp_rms": {k: float(v) for k, v in (r2 or r1).rms.items()},
        "time_gp_s": t_gp, "time_s": time.perf_counter() - t0,
        "n_tension": int(np.sum(axial > 0)), "n_compression": int(np.sum(axial < 0)),
        "max_tension_n": float(max(axial.max(), 0.0)), "max_compression_n": float(max(-axial.min(), 0.0)),
        "backend": r1.backend,
    }
    return {
        "V": f.Vout, "edges": E, "axial_force": axial, "force_density": f.q, "vertex_load": f.load,
        "residual": res_free, "reaction": reaction, "planarity": plan, "free": free, "supported": supported,
        "history": _merged_history(r1, r2), "info": info, "face_vertices": top.face_vertices,
        "face_offsets": top.face_offsets,
    }


def planarize_once(V, face_vertices, face_offsets, *, boundary_vertex=None, vertex_support=None, polygon=None,
                   polygon_z=None, polygon_forces=None, polygon_corner=None, design_V=None, design_F=None,
                   opts: PlanarizeOptions = PlanarizeOptions(), eps: float = 1e-3, glide: bool = True,
                   init_damp: float = 1e-3, nearest_tol: float = 1e-5, support_plane: bool = False,
                   fallback: bool = True, line_search: bool = False, progress=None) -> dict:
    """One planarization from one start (:func:`planarize` tries several). Make the faces of a polygon mesh
    planar and put its members into equilibrium (module doc). The settings are ``opts``
    (:class:`PlanarizeOptions`; ``robust``, ``split_boundary_cells``, ``split_singular_faces`` and
    ``weld_collapsed`` are not read here); the other keyword arguments are internal knobs.

    V (n,3) m; faces in flat storage; boundary_vertex (n,) bool; vertex_support (n,) int8 (codes of
    nodes.records: 0 none, 1 free_z, 2 fixed; -1 inside); polygon (k,2), polygon_z (k,), polygon_forces
    (k,2) N from the Boundary record; design_V/design_F the design surface (StressField) for closeness
    (default: the input mesh itself). Loads: ``panel_load_n_per_m2`` and ``area_load_n_per_m2`` N/m^2 per face
    area, ``member_weight_n_per_m`` N/m per member length, lumped to vertices, in -z (shell mode only).
    mode: "shell", "truss2d" or "auto" (truss2d when polygon_forces are given). glide: boundary
    vertices glide along the polygon and the polygon corners are fixed in x, y (default). load_model:
    "direct" (loads as functions of v with exact Jacobian) or "auxiliary" (edge lengths, vector areas
    and areas as variables, every family quadratic). init_damp: damping (in scaled units) of the least
    squares that gives the initial force densities. iterations / polish_iterations / polish_factor /
    tol / eps / weights / backend: see the module docstring and DEFAULT_WEIGHTS. projection: "nearest"
    (default) runs :func:`least_distance_projection` to the input (``nearest_iterations`` steps, until
    the largest family RMS < ``nearest_tol``; metric: vertices 1, supported vertices ``support_metric``,
    all other variables ``aux_metric``) before the GP polish; "gp" the GP polish alone (damping relative
    to the last iterate, which drifts along the constraint manifold). The guided phase (energies) is
    off by default (``iterations`` = 0): with the least-distance projection it did not reduce the
    movement (measured on graphs/demo.json and the bench cases) and cost time.
    support_plane: start from :func:`support_plane_start` (faces fixed by three supports start in
    their plane). fallback: when the least-distance path misses tol, also run the guided path and keep
    the better (used when :func:`planarize` is called with robust=False; the cascade replaces it).
    line_search: backtracking in :func:`least_distance_projection`. boundary_spacing (1, default 0 =
    off): every gliding boundary member keeps its input orientation and at least this fraction of its
    input length along it (:func:`nodes.planarize.families.spacing_family`, weight of ``glide``);
    without it two gliding vertices may slide onto each other (a collapsed member, counted in
    ``info["n_collapsed_members"]``). nearest_proximal / nearest_refinements: proximal refinement of
    every least-distance step (:func:`least_distance_projection` ``proximal`` / ``refinements``; off by
    default); needed for ``aux_metric`` = 0 (a distance on the vertices only).

    Returns a dict: V (n,3), edges (m,2), axial_force (m,) N, force_density (m,) N/m, vertex_load
    (n,3) N, residual (n,) N, reaction (n,3) N, planarity (nf,), free (n,) bool, supported (n,) bool,
    and ``info`` (metrics: planarity max/mean, residual relative max, movement, iterations, times,
    per-family RMS history).
    """
    t0 = time.perf_counter()
    w = _merged_weights(opts.weights)
    _check_projection_options(opts)
    face_load = opts.panel_load_n_per_m2 + opts.area_load_n_per_m2
    member_weight, backend, fixed_vertices = opts.member_weight_n_per_m, opts.backend, opts.fixed_vertices
    mesh = _mesh_stage(V, face_vertices, face_offsets, boundary_vertex, vertex_support, polygon, polygon_forces,
                       polygon_corner, opts.mode)
    loads = _load_stage(mesh, polygon_forces, face_load, member_weight, init_damp, backend)
    sign = 1 if opts.tension_only else (-1 if opts.compression_only else 0)
    unk = _variable_stage(mesh, loads, support_plane=support_plane, glide=glide, polygon_z=polygon_z,
                          fixed_vertices=fixed_vertices, load_model=opts.load_model, sign=sign,
                          boundary_spacing=opts.boundary_spacing)
    cons = _shape_constraints(mesh, loads, unk, w)
    fixed, fv_user = _fixed_constraint(mesh, loads, unk, fixed_vertices, glide, w)
    if fixed is not None:
        cons.append(fixed)
    cons += _boundary_constraints(mesh, unk, fv_user, glide, polygon_z, w)
    ens = _energy_terms(mesh, unk, fv_user, w, design_V, design_F)
    pr = _projection_stage(unk, cons, ens, loads.supported, opts, fallback=fallback, eps=eps, progress=progress,
                           nearest_tol=nearest_tol, line_search=line_search)
    t_gp = time.perf_counter() - t0
    forces = _force_stage(mesh, loads, unk, pr.X, face_load, member_weight, sign, backend)
    return _result_stage(mesh, loads, unk, pr, forces, [c.name for c in cons], tol=opts.tol, t0=t0, t_gp=t_gp)
