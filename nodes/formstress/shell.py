"""Form + stress optimization for shells (Kilian et al. 2017, section 4.1): a design surface z = s(x, y) and an
Airy potential phi over a triangulated planform, in equilibrium under vertical loads, with principal stress
directions conjugate on the design surface, minimizing the material volume (13) / (16).

Formulation (reduced form of section 4.1; see docs/shell.md for the derivations and the sign checks)
-------------------------------------------------------------------------------------------------
Everything is solved in dimensionless units: lengths / L (L = largest side of the planform's bounding box),
stresses / sigma_ref with sigma_ref = q_ref L (q_ref = the area load, N/m^2), phi / (sigma_ref L^2), loads /
q_ref. Per vertex the variables are

  s, phi                                       nodal values (x, y are fixed)
  s_x, s_y, s_xx, s_xy, s_yy                   derivatives of s                       (paper: 5 variables)
  phi_xx, phi_xy, phi_yy                       Hessian of the Airy potential          (paper: 3 of 9)
  delta                                        sqrt(Delta), Delta = det I = 1 + s_x^2 + s_y^2
  lambda1, lambda2                             eigenvalues of I^-1 Hess(phi)
  sigma1, sigma2                               principal stresses sigma_i = delta lambda_i
  a1, a2                                       eigenvectors (projected principal stress directions)

and the constraint families (residual reported per family, names as in the paper):

  C1  s_d = D_d s  for d in x, y, xx, xy, yy      (linear; D_d = local LSQ fit operators = Equ. (14) with X
                                                   eliminated, nodes.geometry.derivatives)
  C2  phi_d = D_d phi for d in xx, xy, yy          (linear)
  C3  compatibility phi_xxy = phi_xyx ...: holds by construction (phi is one nodal field; reported 0)
  C4  delta^2 = Delta                              (I, Delta are explicit polynomials of s_x, s_y)
  C5  Delta (lambda1 + lambda2) = tr(adj(I) Hphi),  Delta lambda1 lambda2 = det Hphi,  sigma_i = delta lambda_i
  C6  Hphi a_i = lambda_i I a_i,  a_i.a_i = 1,  a1^T I a2 = 0     (b_i = I a_i is explicit)
  C7  a1^T Hess(s) a2 = 0  (Equ. (9), option align_curvature); augmented by (t^T I a1)(t^T I a2) = 0 at the
      boundary (option align_boundary)
  C8  s_xx phi_yy - 2 s_xy phi_xy + s_yy phi_xx = Fbar  (Equ. (10); Fbar = downward load per plan area)
      Fbar = q_plan + p_surface delta + mu delta (|sigma1| + |sigma2|),  mu = g rho_steel / sigma_allow

Boundary families: ``fixed_z`` (s = given z), ``free_edge`` (unsupported edges: Hphi t = 0, i.e. phi is planar
along the edge with continuous gradient, so the edge carries no in-plane and hence no vertical traction),
``pin_phi`` (phi = 0 at three boundary vertices: phi is unique up to a linear function), ``handles``.
Energies: ``target`` (16) with IRLS weights (15), ``reference`` (closeness to the initial surface) and
``fit_smoothness`` (the residual of the Taylor relations (14) "M X = B" on 1-ring edges, which suppresses
nodal oscillations invisible to the fitted derivatives).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from nodegraph.options import option
from nodes.geometry.derivatives import fit_operators
from nodes.geometry.mesh import edges as mesh_edges
from nodes.geometry.mesh import ring_matrix, vertex_areas
from nodes.records import SUPPORT_FIXED, SUPPORT_NONE
from nodes.solver import Constraint, Energy, Variables

__all__ = ["PAPER_SETS", "G", "ShellInputError", "ShellOptions", "ShellProblem", "member_load",
           "optimize_shell", "principal_frames"]

G = 9.81  #: gravity, m/s^2

#: paper constraint sets, in the order of the residual table
PAPER_SETS = ("C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8")

@dataclass(frozen=True)
class ShellOptions:
    """Settings of the shell problem (section 4.1): loads, alignment, energies and the stopping rule
    (FormStressOptimize's shell-mode parameters)."""

    panel_load_n_per_m2: float = option(500.0, unit="N/m^2", min=0.0,
                                        doc="panel weight per SURFACE area (the paper's rho*h*g; 0.5 kN/m^2 is a "
                                            "glass roof); enters (10) as p*delta per plan area")
    panel_density_kg_per_m3: float | None = option(None, unit="kg/m^3", min=0.0,
                                                   doc="alternative to panel_load_n_per_m2: panel density rho (with "
                                                       "panel_thickness_m h, the load is rho h g per surface area)")
    panel_thickness_m: float | None = option(None, unit="m", min=0.0,
                                             doc="panel thickness h (see above)")
    area_load_n_per_m2: float = option(1000.0, unit="N/m^2", min=0.0,
                                       doc="further area load (maintenance, snow), per PLAN area unless "
                                           "area_load_reference='surface'")
    area_load_reference: str = option("plan", choices=("plan", "surface"),
                                      doc="whether area_load_n_per_m2 is per plan area (snow) or per surface area")
    include_member_weight: bool = option(True,
                                         doc="add the fully stressed members' own weight mu(|l1|+|l2|)Delta to the "
                                             "load (section 4.1 'constants')")
    steel_density_kg_per_m3: float = option(7850.0, unit="kg/m^3", min=0.0,
                                            doc="member density")
    allowable_stress_pa: float = option(235000000.0, unit="Pa", min=1.0,
                                        doc="allowable member stress (|sigma_max| = |sigma_min|, Equ. (12))")
    min_member_weight_n_per_m: float = option(15.0, unit="N/m", min=0.0,
                                              doc="with include_member_weight: weight per metre of the lightest "
                                                  "member; the members' weight per surface area in each principal "
                                                  "direction is at least min_member_weight_n_per_m / "
                                                  "member_spacing_m (self-weight-only shells get a real load)")
    member_spacing_m: float = option(1.25, unit="m", min=0.001,
                                     doc="expected member spacing (the quad mesh's edge length, QuadExtract "
                                         "edge_length)")
    align_curvature: bool = option(True,
                                   doc="principal stress directions conjugate on the design surface (Equ. (9), C7)")
    alignment_ramp_iterations: int = option(20, unit="1", min=0, max=10000,
                                            doc="continuation of the alignment weight: C7's weight grows "
                                                "geometrically from 1/100 of its value to its value over the first "
                                                "this many steps (0: off)")
    alignment_continuation: bool = option(False,
                                          doc="with align_curvature: first optimize without (9), then switch (9) on "
                                              "from that form (both within the max_iterations budget)")
    corner_alignment_rings: int = option(1, unit="1", min=0, max=10,
                                         doc="C7 (Equ. (9)) is not imposed within this many vertex rings of a "
                                             "corner where an unsupported edge meets a supported one (docs/shell.md "
                                             "'Corners'; 0: imposed everywhere)")
    align_boundary: bool = option(False,
                                  doc="augmented C7: one principal stress direction tangent to the boundary")
    handles: list | None = option(None, type="array", unit="m",
                                  doc="[[x, y, z_target], ...]: pull the nearest vertex to height z_target (Fig. 8)")
    handle_weight: float = option(1.0, unit="1", min=0.0,
                                  doc="weight of the handle family")
    reference_weight: float = option(0.0001, unit="1", min=0.0,
                                     doc="weight of closeness of s to the initial (reference) surface")
    target_weight: float = option(0.001, unit="1", min=0.0,
                                  doc="weight of the target functional (16) (Fig. 13: 1e-8 ... 1e-2)")
    smoothness_weight: float = option(0.1, unit="1", min=0.0,
                                      doc="weight of the Taylor-fit residual (14) of phi on 1-ring edges "
                                          "(suppresses nodal oscillations of phi that the fitted derivatives do not "
                                          "see)")
    smoothness_s_weight: float = option(0.01, unit="1", min=0.0,
                                        doc="weight of the Taylor-fit residual (14) of s on 1-ring edges (with 0.1 "
                                            "the form flattened once the support heights were exact: ellipse 14.4 "
                                            "-> 40.4 MN m)")
    weights: dict | None = option(None, type="json", unit="1",
                                  doc="optional per-family weights, e.g. {\"C7\": 1.0, \"C8\": 1.0, \"fixed_z\": "
                                      "10.0} (defaults: 1, boundary families 10, C7 and C7_boundary 0.1: C7's "
                                      "stopping bound is alignment_tol)")
    initial_rise_m: float | None = option(None, unit="m",
                                          doc="rise added to the mesh's initial z as a Poisson bump vanishing on "
                                              "the supported boundary (default 0.15 x the smaller planform side; 0 "
                                              "keeps the mesh's z)")
    irls_eps: float = option(0.0001, unit="1", min=0.0,
                             doc="IRLS regularizer epsilon of Equ. (15), in dimensionless stress^2")
    max_iterations: int = option(300, unit="1", min=0, max=10000,
                                 doc="budget of guided projection steps over all phases; the run stops earlier when "
                                     "the stopping rule holds (docs/shell.md 'Stopping rule') and warns when it did "
                                     "not")
    soft_support_iterations: int = option(40, unit="1", min=0, max=10000,
                                          doc="at most this many first steps hold the fixed support heights softly "
                                              "(family fixed_z, weight 10), then the heights are set exactly and "
                                              "eliminated from the unknowns for the rest of the run; 0 holds them "
                                              "exactly from the start")
    tol: float = option(0.001, unit="1", min=0.0,
                        doc="stopping rule: every constraint family's RMS residual (dimensionless units, "
                            "docs/shell.md) below tol ...")
    alignment_tol: float = option(0.01, unit="1", min=0.0,
                                  doc="stopping rule: the RMS bound for the direction families C6 (eigenvectors), "
                                      "C7 and C7_boundary (alignment (9)) instead of tol; they only define the "
                                      "principal directions a_i, not the equilibrium or the target (C7 = 0.01 is "
                                      "about 1 deg of misalignment where the principal curvatures differ by 0.5/L; "
                                      "the metrics report the angles)")
    target_rtol: float = option(0.001, unit="1", min=0.0,
                                doc="... and the target (13) changed by less than target_rtol (relative, per unit "
                                    "step length) in each of the last two steps")
    continuation_interval: int = option(10, unit="1", min=0, max=10000,
                                        doc="weight continuation: every this many steps, each constraint family "
                                            "above its stopping bound whose RMS fell by less than 10 % over them gets "
                                            "twice its weight (per phase; docs/shell.md 'Weight continuation'; 0: off)")
    continuation_max_factor: float = option(100.0, unit="1", min=1.0,
                                            doc="weight continuation: at most this multiple of a family's weight")
    damping: float = option(0.001, unit="1", min=1e-08,
                            doc="guided projection damping epsilon (the step minimizes ... + eps^2 |X - X_n|^2)")
    fit_rings: int = option(2, unit="1", min=1, max=4,
                            doc="ring size of the derivative fits (14)")

DEFAULT_WEIGHTS = {"C1": 1.0, "C2": 1.0, "C4": 1.0, "C5": 1.0, "C6": 1.0, "C7": 0.1, "C7_boundary": 0.1,
                   "C8": 1.0, "fixed_z": 10.0, "free_edge": 10.0, "pin_phi": 10.0}

#: families that only define the principal directions a_i (stopping bound alignment_tol)
ALIGNMENT_FAMILIES = ("C6", "C7", "C7_boundary")

#: families that are the user's pulls, met as far as the others allow: not in the stopping rule, `above_tol`,
#: `worst_family` or the weight continuation
PULL_FAMILIES = ("handles",)

NAMES = ("s", "phi", "s_x", "s_y", "s_xx", "s_xy", "s_yy", "phi_xx", "phi_xy", "phi_yy", "delta",
         "lambda1", "lambda2", "sigma1", "sigma2", "a1_x", "a1_y", "a2_x", "a2_y")


class _Rows:
    """Collects row blocks (residual, [(column index array, derivative array), ...]) into (phi, csr J)."""

    def __init__(self, N: int):
        self.N, self.m = N, 0
        self.res, self.r, self.c, self.v = [], [], [], []

    def add(self, res, entries):
        res = np.asarray(res, dtype=np.float64)
        m = res.size
        rows = self.m + np.arange(m)
        for cols, vals in entries:
            self.r.append(rows)
            self.c.append(np.asarray(cols))
            self.v.append(np.broadcast_to(np.asarray(vals, dtype=np.float64), (m,)))
        self.res.append(res)
        self.m += m

    def build(self):
        if not self.res:
            return np.zeros(0), sp.csr_matrix((0, self.N))
        J = sp.csr_matrix((np.concatenate(self.v), (np.concatenate(self.r), np.concatenate(self.c))),
                          shape=(self.m, self.N))
        return np.concatenate(self.res), J


def principal_frames(A: np.ndarray, I: np.ndarray):
    """Generalized eigen-decomposition A a = lambda I a for batches of symmetric 2x2 (A) and SPD 2x2 (I).

    Returns (lam (n,2) descending, vec (n,2,2) with vec[:, :, j] the eigenvector of lam[:, j], a^T a = 1).
    Used for the principal stresses (A = Hess phi) and the principal curvatures (A = Hess s / delta).
    """
    Lc = np.linalg.cholesky(I)
    Li = np.linalg.inv(Lc)
    M = Li @ A @ np.swapaxes(Li, 1, 2)
    M = 0.5 * (M + np.swapaxes(M, 1, 2))
    lam, U = np.linalg.eigh(M)
    lam, U = lam[:, ::-1], U[:, :, ::-1]
    vec = np.swapaxes(Li, 1, 2) @ U
    vec /= np.linalg.norm(vec, axis=1, keepdims=True)
    return lam, vec


def _first_form(sx, sy):
    n = len(sx)
    I = np.empty((n, 2, 2))
    I[:, 0, 0] = 1 + sx * sx
    I[:, 0, 1] = I[:, 1, 0] = sx * sy
    I[:, 1, 1] = 1 + sy * sy
    return I


def _sym(a, b, c):
    M = np.empty((len(a), 2, 2))
    M[:, 0, 0], M[:, 0, 1], M[:, 1, 0], M[:, 1, 1] = a, b, b, c
    return M


class ShellInputError(ValueError):
    """Invalid shell input; ``param`` names the offending parameter (or ``input`` the input port)."""

    def __init__(self, message: str, param: str | None = None, input: str | None = None):
        super().__init__(message)
        self.param, self.input = param, input


def member_load(sigma1, sigma2, mu, w_min, eps):
    """Members' weight per surface area and its derivatives d/dsigma1, d/dsigma2.

    Per principal direction i the fully stressed members weigh mu |sigma_i|_e (section 4.1 'constants',
    |x|_e = sqrt(x^2 + eps)), but at least w_min (the lightest member's weight per metre over the member spacing):
    m_i = smax(mu |sigma_i|_e, w_min), smax(a, b) = (a + b + sqrt((a - b)^2 + eta^2)) / 2 with eta = w_min / 20 (a
    smooth maximum, within eta/2 of max(a, b)). Units: sigma in N/m (or dimensionless), mu in 1/m, w_min in N/m^2
    (or the same dimensionless units). Returns (m1 + m2, dm1/dsigma1, dm2/dsigma2).
    """
    eta2 = (w_min / 20.0) ** 2
    out, ders = 0.0, []
    for sg in (sigma1, sigma2):
        ab = np.sqrt(sg * sg + eps)
        a = mu * ab
        da = mu * sg / ab
        if w_min > 0:
            r = np.sqrt((a - w_min) ** 2 + eta2)
            m = 0.5 * (a + w_min + r)
            dm = 0.5 * (1.0 + (a - w_min) / r) * da
        else:
            m, dm = a, da
        out = out + m
        ders.append(dm)
    return out, ders[0], ders[1]


class ShellProblem:
    """The dimensionless shell problem on one mesh: operators, index sets, loads, variables and families."""

    def __init__(self, mesh: dict, boundary: dict, opts: ShellOptions = ShellOptions()):
        V = np.asarray(mesh["V"], dtype=np.float64)
        F = np.asarray(mesh["F"], dtype=np.int64)
        self.n = len(V)
        self.F = F
        P = np.asarray(boundary["polygon"], dtype=np.float64)
        self.center = 0.5 * (P.min(0) + P.max(0))
        self.L = float(np.ptp(P, axis=0).max())
        self.z_offset = float(np.mean(V[mesh["boundary_vertex"], 2]))
        self.V2 = (V[:, :2] - self.center) / self.L
        self.z_mesh = V[:, 2].copy()
        support = np.asarray(mesh["vertex_support"], dtype=np.int64)
        self.support = support
        self.boundary_vertex = np.asarray(mesh["boundary_vertex"], dtype=bool)
        if not np.any(support > SUPPORT_NONE):
            raise ShellInputError("the shell has no supported boundary edge (BoundaryInput support 'fixed' or "
                                  "'free_z' on at least one edge): vertical loads cannot be carried", input="boundary")
        # --- loads (Equ. (10)): Fbar = q_plan + p_surf delta + mu delta (|sigma1| + |sigma2|), N/m^2
        if (opts.panel_density_kg_per_m3 is None) != (opts.panel_thickness_m is None):
            raise ShellInputError("give both panel_density_kg_per_m3 and panel_thickness_m, or neither",
                                  param="panel_density_kg_per_m3" if opts.panel_density_kg_per_m3 is None else
                                  "panel_thickness_m")
        panel_load = float(opts.panel_load_n_per_m2)
        if opts.panel_density_kg_per_m3 is not None:
            panel_load = float(opts.panel_density_kg_per_m3) * float(opts.panel_thickness_m) * G
        area_load = float(opts.area_load_n_per_m2)
        q_plan = area_load if opts.area_load_reference == "plan" else 0.0
        p_surf = panel_load + (area_load if opts.area_load_reference == "surface" else 0.0)
        self.q_plan_si, self.p_surf_si = q_plan, p_surf
        weigh = bool(opts.include_member_weight)
        self.mu_si = G * float(opts.steel_density_kg_per_m3) / float(opts.allowable_stress_pa) if weigh else 0.0
        # the lightest members' weight per surface area and principal direction (N/m^2)
        self.w_min_si = float(opts.min_member_weight_n_per_m) / float(opts.member_spacing_m) if weigh else 0.0
        self.q_ref = q_plan + p_surf + 2.0 * self.w_min_si
        if not (math.isfinite(self.q_ref) and self.q_ref > 0.0):
            raise ShellInputError(
                "the shell carries no load: panel_load_n_per_m2, area_load_n_per_m2 and the members' minimum weight "
                "(include_member_weight with min_member_weight_n_per_m > 0) are all zero", param="area_load_n_per_m2")
        self.sigma_ref = self.q_ref * self.L  # N/m
        self.rho_steel, self.f_allow = float(opts.steel_density_kg_per_m3), float(opts.allowable_stress_pa)
        self.q_hat, self.p_hat = q_plan / self.q_ref, p_surf / self.q_ref
        self.mu_hat = self.mu_si * self.L
        self.w_min_hat = self.w_min_si / self.q_ref
        self.align_curvature, self.align_boundary = bool(opts.align_curvature), bool(opts.align_boundary)
        self.alignment_continuation = bool(opts.alignment_continuation)
        self.damping = float(opts.damping)
        self.alignment_ramp_iterations = int(opts.alignment_ramp_iterations)
        self.max_iterations = int(opts.max_iterations)
        self.soft_support_iterations = int(opts.soft_support_iterations)
        self.reference_weight, self.target_weight = float(opts.reference_weight), float(opts.target_weight)
        self.smoothness_weight, self.handle_weight = float(opts.smoothness_weight), float(opts.handle_weight)
        self.irls_eps = float(opts.irls_eps)
        self.tol, self.target_rtol = float(opts.tol), float(opts.target_rtol)
        self.alignment_tol = float(opts.alignment_tol)
        self.continuation_interval = int(opts.continuation_interval)
        self.continuation_max_factor = float(opts.continuation_max_factor)
        self.w = dict(DEFAULT_WEIGHTS)
        for k, v in (opts.weights or {}).items():
            if k not in DEFAULT_WEIGHTS and k not in ("target", "reference", "smoothness", "smoothness_s",
                                                      "smoothness_phi", "handles"):
                raise ShellInputError(f"unknown weight key {k!r}; known: {sorted(DEFAULT_WEIGHTS)} + target, "
                                      "reference, smoothness, smoothness_s, smoothness_phi, handles", param="weights")
            self.w[k] = float(v)
        self.target_weight = float(self.w.pop("target", self.target_weight))
        self.reference_weight = float(self.w.pop("reference", self.reference_weight))
        sm = self.w.pop("smoothness", None)  # both fields; smoothness_s / smoothness_phi one of them
        self.smoothness_weight = float(sm) if sm is not None else self.smoothness_weight
        s_default = sm if sm is not None else opts.smoothness_s_weight
        self.smoothness_s_weight = float(self.w.pop("smoothness_s", s_default))
        self.smoothness_phi_weight = float(self.w.pop("smoothness_phi", self.smoothness_weight))
        self.handle_weight = float(self.w.pop("handles", self.handle_weight))
        # --- geometry
        self.A = vertex_areas(self.V2, F)  # dimensionless plan areas of influence (Equ. (16))
        self.D = fit_operators(self.V2, F, degree=2, rings=int(opts.fit_rings))
        self.eq_idx = np.flatnonzero(support <= SUPPORT_NONE)  # interior (-1) and unsupported boundary (0)
        self.fixed_idx = np.flatnonzero(support == SUPPORT_FIXED)
        self.c7_idx = np.arange(self.n)
        self._corner_exemptions(mesh, boundary, int(opts.corner_alignment_rings))
        self._boundary_tangents(mesh, boundary)
        self.handle_idx, self.handle_z = self._handles(opts.handles)
        self.s_ref = self._initial_surface(opts.initial_rise_m)

    def family_tol(self, name: str) -> float:
        """RMS bound of a family in the stopping rule: alignment_tol for the direction families, tol otherwise."""
        return self.alignment_tol if name in ALIGNMENT_FAMILIES else self.tol

    # ------------------------------------------------------------------ setup helpers
    def _corner_exemptions(self, mesh, boundary, rings):
        """Pointwise conditions left out at polygon corners (docs/shell.md 'Corners').

        * A corner between two unsupported edges carries the free-edge rows Hphi t = 0 for both tangents, hence
          Hphi = 0 there (no stress at a free corner), and (10) would read 0 = Fbar > 0: it is not imposed at such a
          corner (its plan area of influence is a few percent of one mesh cell).
        * C7 (Equ. (9)) is left out within ``rings`` rings of a corner where an unsupported edge meets a supported
          one: there the one-sided fits of Hess s and the principal directions, uniaxial along the free edge, meet
          the support's straight height profile, and the run did not reach the alignment bound with them."""
        vc = np.asarray(mesh["vertex_corner"], dtype=np.int64)
        kind = np.broadcast_to(np.asarray(boundary["support"], dtype=np.int64), (len(boundary["polygon"]),))
        cv = np.flatnonzero(vc >= 0)
        k_in, k_out = kind[(vc[cv] - 1) % len(kind)], kind[vc[cv] % len(kind)]
        self.free_corner_idx = cv[(k_in == SUPPORT_NONE) & (k_out == SUPPORT_NONE)]
        self.mixed_corner_idx = cv[(k_in == SUPPORT_NONE) != (k_out == SUPPORT_NONE)]
        self.eq_idx = np.setdiff1d(self.eq_idx, self.free_corner_idx)
        if rings > 0 and self.mixed_corner_idx.size:
            near = ring_matrix(self.F, rings, self.n)[self.mixed_corner_idx].sum(axis=0)
            self.c7_idx = np.flatnonzero(np.asarray(near).ravel() == 0)

    def _boundary_tangents(self, mesh, boundary):
        P = np.asarray(boundary["polygon"], dtype=np.float64)
        npoly = len(P)
        Tpoly = np.roll(P, -1, axis=0) - P
        Tpoly /= np.linalg.norm(Tpoly, axis=1, keepdims=True)
        ve = np.asarray(mesh["vertex_edge"], dtype=np.int64)
        vc = np.asarray(mesh["vertex_corner"], dtype=np.int64)
        free = np.flatnonzero(self.support == SUPPORT_NONE)
        # free-edge rows: one tangent per free vertex; corners between two free edges get both tangents
        fv, ft = [free], [Tpoly[ve[free]]]
        corner_free = free[vc[free] >= 0]
        if corner_free.size:
            fv.append(corner_free)
            ft.append(Tpoly[(vc[corner_free] - 1) % npoly])
        self.free_idx = np.concatenate(fv)
        self.free_t = np.concatenate(ft) if self.free_idx.size else np.zeros((0, 2))
        # boundary alignment: non-corner boundary vertices with their polygon edge tangent
        bnd = np.flatnonzero(self.boundary_vertex & (vc < 0))
        self.align_b_idx = bnd
        self.align_b_t = Tpoly[ve[bnd]]
        # phi pins: three boundary vertices spread along the loop
        loop = np.asarray(mesh["boundary_loop"], dtype=np.int64)
        self.pin_idx = loop[(np.arange(3) * len(loop)) // 3]

    def _handles(self, handles):
        if handles is None or len(handles) == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        H = np.asarray(handles, dtype=np.float64)
        if H.ndim != 2 or H.shape[1] != 3:
            raise ShellInputError(f"handles must be [[x, y, z_target], ...], got shape {H.shape}", param="handles")
        xy = (H[:, :2] - self.center) / self.L
        d = ((self.V2[None, :, :] - xy[:, None, :]) ** 2).sum(-1)
        return d.argmin(1), (H[:, 2] - self.z_offset) / self.L

    def _initial_surface(self, rise):
        """Mesh z plus a Poisson bump (-Lap u = 1, u = 0 on the supported boundary) scaled to the rise."""
        import igl

        s0 = (self.z_mesh - self.z_offset) / self.L
        P = np.ptp(self.V2, axis=0)
        rise_hat = 0.15 * float(P.min()) if rise is None else float(rise) / self.L
        if rise_hat == 0.0:
            return s0
        V3 = np.c_[self.V2, np.zeros(self.n)]
        Lc = igl.cotmatrix(V3, self.F)
        M = igl.massmatrix(V3, self.F, igl.MASSMATRIX_TYPE_VORONOI)
        sup = np.flatnonzero(self.support > SUPPORT_NONE)
        free = np.setdiff1d(np.arange(self.n), sup)
        u = np.zeros(self.n)
        rhs = M.diagonal()[free]
        u[free] = sp.linalg.splu(sp.csc_matrix(-Lc[free][:, free])).solve(rhs)
        return s0 + rise_hat * u / np.abs(u).max()

    # ------------------------------------------------------------------ variables and initial values
    def variables(self, s0=None):
        """Variables with consistent initial values: s0, phi from a linear equilibrium solve, closed-form
        derivatives, eigenvalues and eigenvectors."""
        s0 = self.s_ref if s0 is None else s0
        phi0 = self.initial_phi(s0)
        init = self.derived(s0, phi0)
        var = Variables()
        for name in NAMES:
            var.add(name, init[name])
        self.var = var
        self.off = {name: var[name].start for name in NAMES}
        self.N = var.size
        self._linear = self._build_linear()
        return var

    def derived(self, s, phi):
        """All per-vertex auxiliaries computed in closed form from nodal s, phi (dimensionless)."""
        D = self.D
        out = {"s": s, "phi": phi}
        for d in ("x", "y", "xx", "xy", "yy"):
            out["s_" + d] = D[d] @ s
        for d in ("xx", "xy", "yy"):
            out["phi_" + d] = D[d] @ phi
        I = _first_form(out["s_x"], out["s_y"])
        out["delta"] = np.sqrt(1 + out["s_x"] ** 2 + out["s_y"] ** 2)
        lam, vec = principal_frames(_sym(out["phi_xx"], out["phi_xy"], out["phi_yy"]), I)
        out["lambda1"], out["lambda2"] = lam[:, 0], lam[:, 1]
        out["sigma1"], out["sigma2"] = out["delta"] * lam[:, 0], out["delta"] * lam[:, 1]
        out["a1_x"], out["a1_y"] = vec[:, 0, 0], vec[:, 1, 0]
        out["a2_x"], out["a2_y"] = vec[:, 0, 1], vec[:, 1, 1]
        return out

    def initial_phi(self, s):
        """Least-squares Airy potential for a given surface: (10) with the panel + area loads, free edges,
        pins, and a small minimum-stress regularizer (sum A |Hess phi|^2)."""
        D, n = self.D, self.n
        sx, sy = D["x"] @ s, D["y"] @ s
        sxx, sxy, syy = D["xx"] @ s, D["xy"] @ s, D["yy"] @ s
        delta = np.sqrt(1 + sx * sx + sy * sy)
        e = self.eq_idx
        E = (sp.diags(sxx) @ D["yy"] - 2 * sp.diags(sxy) @ D["xy"] + sp.diags(syy) @ D["xx"]).tocsr()[e]
        rhs_e = self.q_hat + (self.p_hat + 2.0 * self.w_min_hat) * delta[e]
        blocks, rhs = [E], [rhs_e]
        if self.free_idx.size:
            Fe = self._free_edge_matrix_phi()
            blocks.append(10.0 * Fe)
            rhs.append(np.zeros(Fe.shape[0]))
        Pn = sp.csr_matrix((np.ones(3), (np.arange(3), self.pin_idx)), shape=(3, n))
        blocks.append(10.0 * Pn)
        rhs.append(np.zeros(3))
        ra = np.sqrt(self.A / self.A.mean())
        beta = 1e-3
        for d in ("xx", "xy", "yy"):
            blocks.append(beta * sp.diags(ra) @ D[d])
            rhs.append(np.zeros(n))
        Rf = self._fit_residual_matrix()
        blocks.append(math.sqrt(self.smoothness_weight) * Rf)
        rhs.append(np.zeros(Rf.shape[0]))
        M = sp.vstack(blocks).tocsr()
        b = np.concatenate(rhs)
        from nodes.solver import make_backend

        be = make_backend("auto")
        be.factorize((M.T @ M + 1e-12 * sp.identity(n)).tocsc())
        return be.solve(M.T @ b)

    def _free_edge_matrix_phi(self):
        """Rows t^T Hphi t and n^T Hphi t (n = outward normal) as linear operators of nodal phi."""
        D, idx, t = self.D, self.free_idx, self.free_t
        nrm = np.c_[t[:, 1], -t[:, 0]]
        Dxx, Dxy, Dyy = (D[d][idx] for d in ("xx", "xy", "yy"))
        r1 = sp.diags(t[:, 0] ** 2) @ Dxx + sp.diags(2 * t[:, 0] * t[:, 1]) @ Dxy + sp.diags(t[:, 1] ** 2) @ Dyy
        r2 = (sp.diags(nrm[:, 0] * t[:, 0]) @ Dxx + sp.diags(nrm[:, 0] * t[:, 1] + nrm[:, 1] * t[:, 0]) @ Dxy
              + sp.diags(nrm[:, 1] * t[:, 1]) @ Dyy)
        return sp.vstack([r1, r2]).tocsr()

    def _fit_residual_matrix(self):
        """Residual of the Taylor relations (14) on directed 1-ring edges v->w, divided by |w-v|^2:
        f(w) - f(v) - grad f(v).d - 1/2 d^T Hess f(v) d, as a linear operator on nodal f (rows = edges)."""
        if hasattr(self, "_Rfit"):
            return self._Rfit
        E = mesh_edges(self.F)
        E = np.r_[E, E[:, ::-1]]
        v, w = E[:, 0], E[:, 1]
        d = self.V2[w] - self.V2[v]
        l2 = (d * d).sum(1)
        m, n = len(E), self.n
        Sw = sp.csr_matrix((np.ones(m), (np.arange(m), w)), shape=(m, n))
        Sv = sp.csr_matrix((np.ones(m), (np.arange(m), v)), shape=(m, n))
        D = self.D
        R = (Sw - Sv - sp.diags(d[:, 0]) @ D["x"][v] - sp.diags(d[:, 1]) @ D["y"][v]
             - sp.diags(0.5 * d[:, 0] ** 2) @ D["xx"][v] - sp.diags(d[:, 0] * d[:, 1]) @ D["xy"][v]
             - sp.diags(0.5 * d[:, 1] ** 2) @ D["yy"][v])
        self._Rfit = (sp.diags(1.0 / l2) @ R).tocsr()
        self._Rfit_center = v
        return self._Rfit

    # ------------------------------------------------------------------ families
    def _col(self, name, idx):
        return self.off[name] + idx

    def _get(self, X, name, idx=None):
        o = self.off[name]
        return X[o:o + self.n] if idx is None else X[o + idx]

    def _build_linear(self):
        """Constant Jacobians of the linear families C1, C2, fixed_z, free_edge, pin_phi, handles."""
        n, N, D = self.n, self.N, self.D
        eye = sp.identity(n, format="csr")

        def place(blocks):  # blocks: list of (name, (m, n) matrix) -> (m, N)
            m = blocks[0][1].shape[0]
            cols = []
            for name, M in blocks:
                M = sp.csr_matrix(M)
                cols.append(sp.csr_matrix((M.data, M.indices + self.off[name], M.indptr), shape=(m, N)))
            out = cols[0]
            for c in cols[1:]:
                out = out + c
            return out.tocsr()

        lin = {}
        lin["C1"] = (sp.vstack([place([("s", D[d]), ("s_" + d, -eye)]) for d in ("x", "y", "xx", "xy", "yy")])
                     .tocsr(), np.zeros(5 * n))
        lin["C2"] = (sp.vstack([place([("phi", D[d]), ("phi_" + d, -eye)]) for d in ("xx", "xy", "yy")]).tocsr(),
                     np.zeros(3 * n))
        if self.fixed_idx.size:
            z = (self.z_mesh[self.fixed_idx] - self.z_offset) / self.L
            lin["fixed_z"] = (place([("s", eye[self.fixed_idx])]), z)
        if self.free_idx.size:
            # Hphi t = 0 in terms of the phi_d variables (C2 links them to nodal phi)
            idx, t = self.free_idx, self.free_t
            m = len(idx)
            nrm = np.c_[t[:, 1], -t[:, 0]]
            S = sp.csr_matrix((np.ones(m), (np.arange(m), idx)), shape=(m, n))
            r1 = place([("phi_xx", sp.diags(t[:, 0] ** 2) @ S), ("phi_xy", sp.diags(2 * t[:, 0] * t[:, 1]) @ S),
                        ("phi_yy", sp.diags(t[:, 1] ** 2) @ S)])
            r2 = place([("phi_xx", sp.diags(nrm[:, 0] * t[:, 0]) @ S),
                        ("phi_xy", sp.diags(nrm[:, 0] * t[:, 1] + nrm[:, 1] * t[:, 0]) @ S),
                        ("phi_yy", sp.diags(nrm[:, 1] * t[:, 1]) @ S)])
            lin["free_edge"] = (sp.vstack([r1, r2]).tocsr(), np.zeros(2 * m))
        lin["pin_phi"] = (place([("phi", eye[self.pin_idx])]), np.zeros(3))
        if self.handle_idx.size:
            lin["handles"] = (place([("s", eye[self.handle_idx])]), self.handle_z)
        Rf = self._fit_residual_matrix()
        # s: no rows centred at supported vertices, whose one-sided fits cannot follow the steep slope a shell may
        # have at its support; with them the form flattened once the support heights were exact
        keep = self.support[self._Rfit_center] <= SUPPORT_NONE
        lin["fit_s"] = (place([("s", Rf[keep])]), np.zeros(int(keep.sum())))
        lin["fit_phi"] = (place([("phi", Rf)]), np.zeros(Rf.shape[0]))
        return lin

    def _linear_fn(self, key):
        J, b = self._linear[key]

        def fn(X):
            return J @ X - b, J
        return fn

    def fn_C4(self, X):
        """C4: delta^2 - (1 + s_x^2 + s_y^2) = 0 (I and Delta explicit in s_x, s_y; Equ. (7), (8))."""
        ix = np.arange(self.n)
        sx, sy, d = (self._get(X, k) for k in ("s_x", "s_y", "delta"))
        R = _Rows(self.N)
        R.add(d * d - 1 - sx * sx - sy * sy,
              [(self._col("delta", ix), 2 * d), (self._col("s_x", ix), -2 * sx), (self._col("s_y", ix), -2 * sy)])
        return R.build()

    def fn_C5(self, X):
        """C5: Delta(l1 + l2) = tr(adj(I) Hphi), Delta l1 l2 = det Hphi, sigma_i = delta lambda_i."""
        ix = np.arange(self.n)
        g = {k: self._get(X, k) for k in NAMES}
        sx, sy, pxx, pxy, pyy = g["s_x"], g["s_y"], g["phi_xx"], g["phi_xy"], g["phi_yy"]
        l1, l2, d = g["lambda1"], g["lambda2"], g["delta"]
        Dl = 1 + sx * sx + sy * sy
        c = self._col
        R = _Rows(self.N)
        tr = pxx * (1 + sy * sy) - 2 * pxy * sx * sy + pyy * (1 + sx * sx)
        R.add(Dl * (l1 + l2) - tr,
              [(c("lambda1", ix), Dl), (c("lambda2", ix), Dl),
               (c("s_x", ix), 2 * sx * (l1 + l2) + 2 * pxy * sy - 2 * pyy * sx),
               (c("s_y", ix), 2 * sy * (l1 + l2) - 2 * pxx * sy + 2 * pxy * sx),
               (c("phi_xx", ix), -(1 + sy * sy)), (c("phi_xy", ix), 2 * sx * sy), (c("phi_yy", ix), -(1 + sx * sx))])
        R.add(Dl * l1 * l2 - (pxx * pyy - pxy * pxy),
              [(c("lambda1", ix), Dl * l2), (c("lambda2", ix), Dl * l1), (c("s_x", ix), 2 * sx * l1 * l2),
               (c("s_y", ix), 2 * sy * l1 * l2), (c("phi_xx", ix), -pyy), (c("phi_yy", ix), -pxx),
               (c("phi_xy", ix), 2 * pxy)])
        for i, (lam, sig) in enumerate(((l1, "sigma1"), (l2, "sigma2"))):
            R.add(g[sig] - d * lam, [(c(sig, ix), 1.0), (c("delta", ix), -lam), (c(f"lambda{i + 1}", ix), -d)])
        return R.build()

    def fn_C6(self, X):
        """C6: Hphi a_i = lambda_i I a_i (b_i = I a_i explicit), a_i.a_i = 1, a1^T I a2 = 0."""
        ix = np.arange(self.n)
        g = {k: self._get(X, k) for k in NAMES}
        sx, sy, pxx, pxy, pyy = g["s_x"], g["s_y"], g["phi_xx"], g["phi_xy"], g["phi_yy"]
        Ixx, Ixy, Iyy = 1 + sx * sx, sx * sy, 1 + sy * sy
        c = self._col
        R = _Rows(self.N)
        for i in (1, 2):
            ax, ay, lam = g[f"a{i}_x"], g[f"a{i}_y"], g[f"lambda{i}"]
            bx, by = Ixx * ax + Ixy * ay, Ixy * ax + Iyy * ay
            # d(I a)/d s_x = (2 sx ax + sy ay, sy ax); d(I a)/d s_y = (sx ay, sx ax + 2 sy ay)
            R.add(pxx * ax + pxy * ay - lam * bx,
                  [(c("phi_xx", ix), ax), (c("phi_xy", ix), ay), (c(f"lambda{i}", ix), -bx),
                   (c(f"a{i}_x", ix), pxx - lam * Ixx), (c(f"a{i}_y", ix), pxy - lam * Ixy),
                   (c("s_x", ix), -lam * (2 * sx * ax + sy * ay)), (c("s_y", ix), -lam * sx * ay)])
            R.add(pxy * ax + pyy * ay - lam * by,
                  [(c("phi_xy", ix), ax), (c("phi_yy", ix), ay), (c(f"lambda{i}", ix), -by),
                   (c(f"a{i}_x", ix), pxy - lam * Ixy), (c(f"a{i}_y", ix), pyy - lam * Iyy),
                   (c("s_x", ix), -lam * sy * ax), (c("s_y", ix), -lam * (sx * ax + 2 * sy * ay))])
            R.add(ax * ax + ay * ay - 1, [(c(f"a{i}_x", ix), 2 * ax), (c(f"a{i}_y", ix), 2 * ay)])
        a1x, a1y, a2x, a2y = g["a1_x"], g["a1_y"], g["a2_x"], g["a2_y"]
        R.add(a1x * (Ixx * a2x + Ixy * a2y) + a1y * (Ixy * a2x + Iyy * a2y),
              [(c("a1_x", ix), Ixx * a2x + Ixy * a2y), (c("a1_y", ix), Ixy * a2x + Iyy * a2y),
               (c("a2_x", ix), Ixx * a1x + Ixy * a1y), (c("a2_y", ix), Ixy * a1x + Iyy * a1y),
               (c("s_x", ix), 2 * sx * a1x * a2x + sy * (a1x * a2y + a1y * a2x)),
               (c("s_y", ix), sx * (a1x * a2y + a1y * a2x) + 2 * sy * a1y * a2y)])
        return R.build()

    def fn_C7(self, X):
        """C7: conjugacy a1^T Hess(s) a2 = 0 (Equ. (9)) at every vertex."""
        ix = self.c7_idx
        g = {k: self._get(X, k, ix) for k in ("s_xx", "s_xy", "s_yy", "a1_x", "a1_y", "a2_x", "a2_y")}
        a1x, a1y, a2x, a2y = g["a1_x"], g["a1_y"], g["a2_x"], g["a2_y"]
        hxx, hxy, hyy = g["s_xx"], g["s_xy"], g["s_yy"]
        c = self._col
        R = _Rows(self.N)
        R.add(a1x * (hxx * a2x + hxy * a2y) + a1y * (hxy * a2x + hyy * a2y),
              [(c("a1_x", ix), hxx * a2x + hxy * a2y), (c("a1_y", ix), hxy * a2x + hyy * a2y),
               (c("a2_x", ix), hxx * a1x + hxy * a1y), (c("a2_y", ix), hxy * a1x + hyy * a1y),
               (c("s_xx", ix), a1x * a2x), (c("s_xy", ix), a1x * a2y + a1y * a2x), (c("s_yy", ix), a1y * a2y)])
        return R.build()

    def fn_C7_boundary(self, X):
        """Augmented C7: (t^T I a1)(t^T I a2) = 0 at boundary vertices (t: polygon edge tangent)."""
        ix, t = self.align_b_idx, self.align_b_t
        g = {k: self._get(X, k, ix) for k in ("s_x", "s_y", "a1_x", "a1_y", "a2_x", "a2_y")}
        sx, sy = g["s_x"], g["s_y"]
        tx, ty = t[:, 0], t[:, 1]
        It_x = (1 + sx * sx) * tx + sx * sy * ty
        It_y = sx * sy * tx + (1 + sy * sy) * ty
        u = [It_x * g[f"a{i}_x"] + It_y * g[f"a{i}_y"] for i in (1, 2)]

        def dsx(i):  # t^T (dI/ds_x) a_i
            ax, ay = g[f"a{i}_x"], g[f"a{i}_y"]
            return tx * (2 * sx * ax + sy * ay) + ty * sy * ax

        def dsy(i):
            ax, ay = g[f"a{i}_x"], g[f"a{i}_y"]
            return tx * sx * ay + ty * (sx * ax + 2 * sy * ay)

        c = self._col
        R = _Rows(self.N)
        R.add(u[0] * u[1],
              [(c("a1_x", ix), u[1] * It_x), (c("a1_y", ix), u[1] * It_y), (c("a2_x", ix), u[0] * It_x),
               (c("a2_y", ix), u[0] * It_y), (c("s_x", ix), u[1] * dsx(1) + u[0] * dsx(2)),
               (c("s_y", ix), u[1] * dsy(1) + u[0] * dsy(2))])
        return R.build()

    def fn_C8(self, X):
        """C8: s_xx phi_yy - 2 s_xy phi_xy + s_yy phi_xx - Fbar = 0 (Equ. (10)), at interior and unsupported
        boundary vertices; Fbar = q + p delta + delta (m1 + m2), m_i the members' weight per surface area of
        :func:`member_load` (fully stressed mu |sigma_i|_e with |x|_e = sqrt(x^2 + e), the smooth counterpart of the
        IRLS substitution (15), but at least the lightest members' weight)."""
        ix = self.eq_idx
        g = {k: self._get(X, k, ix) for k in ("s_xx", "s_xy", "s_yy", "phi_xx", "phi_xy", "phi_yy", "delta",
                                                "sigma1", "sigma2")}
        d = g["delta"]
        if self.mu_hat > 0 or self.w_min_hat > 0:
            mem, dm1, dm2 = member_load(g["sigma1"], g["sigma2"], self.mu_hat, self.w_min_hat, self.irls_eps)
        else:
            mem, dm1, dm2 = np.zeros_like(d), np.zeros_like(d), np.zeros_like(d)
        Fbar = self.q_hat + self.p_hat * d + d * mem
        res = g["s_xx"] * g["phi_yy"] - 2 * g["s_xy"] * g["phi_xy"] + g["s_yy"] * g["phi_xx"] - Fbar
        c = self._col
        R = _Rows(self.N)
        R.add(res, [(c("s_xx", ix), g["phi_yy"]), (c("s_xy", ix), -2 * g["phi_xy"]), (c("s_yy", ix), g["phi_xx"]),
                    (c("phi_xx", ix), g["s_yy"]), (c("phi_xy", ix), -2 * g["s_xy"]), (c("phi_yy", ix), g["s_xx"]),
                    (c("delta", ix), -self.p_hat - mem),
                    (c("sigma1", ix), -d * dm1), (c("sigma2", ix), -d * dm2)])
        return R.build()

    def energy_target(self, X, k):
        """Target (16): sum_i (w1 sigma1^2 + w2 sigma2^2) A, w_i = 1/sqrt(lambda_{i,k-1}^2 + eps) (15); as
        linear rows sqrt(w_i A) sigma_i = 0 rebuilt from the current iterate."""
        n = self.n
        rows, cols, vals = [], [], []
        for i in (1, 2):
            lam = self._get(X, f"lambda{i}")
            w = 1.0 / np.sqrt(lam * lam + self.irls_eps)
            rows.append(np.arange(n) + (i - 1) * n)
            cols.append(self._col(f"sigma{i}", np.arange(n)))
            vals.append(np.sqrt(w * self.A))
        K = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(2 * n, self.N))
        return K, np.zeros(2 * n)

    def energy_reference(self, X, k):
        """Closeness to the reference surface: sqrt(A) (s - s_ref) = 0."""
        ra = np.sqrt(self.A)
        K = sp.csr_matrix((ra, (np.arange(self.n), self._col("s", np.arange(self.n)))), shape=(self.n, self.N))
        return K, ra * self.s_ref

    def _lin_energy(self, key):
        J, b = self._linear[key]
        sq = np.sqrt(self.A.mean())

        def fn(X, k):
            return sq * J, sq * b
        return fn

    def families(self):
        """The constraint families (name -> Constraint) and energies of the problem."""
        w = self.w
        cons = [Constraint("C1", self._linear_fn("C1"), w["C1"]), Constraint("C2", self._linear_fn("C2"), w["C2"]),
                Constraint("C4", self.fn_C4, w["C4"]), Constraint("C5", self.fn_C5, w["C5"]),
                Constraint("C6", self.fn_C6, w["C6"])]
        if self.align_curvature:
            w7, K7 = w["C7"], self.alignment_ramp_iterations
            cons.append(Constraint("C7", self.fn_C7, w7 if K7 <= 0 else
                                   (lambda k: w7 * min(1.0, 10.0 ** (-2.0 + 2.0 * k / K7)))))
        if self.align_boundary and self.align_b_idx.size:
            cons.append(Constraint("C7_boundary", self.fn_C7_boundary, w["C7_boundary"]))
        if self.eq_idx.size:
            cons.append(Constraint("C8", self.fn_C8, w["C8"]))
        for key in ("fixed_z", "free_edge", "pin_phi"):
            if key in self._linear:
                cons.append(Constraint(key, self._linear_fn(key), w[key]))
        if "handles" in self._linear and self.handle_weight > 0:
            cons.append(Constraint("handles", self._linear_fn("handles"), self.handle_weight))
        en = []
        if self.target_weight > 0:
            en.append(Energy("target", self.energy_target, self.target_weight))
        if self.reference_weight > 0:
            en.append(Energy("reference", self.energy_reference, self.reference_weight))
        if self.smoothness_s_weight > 0:
            en.append(Energy("fit_smoothness_s", self._lin_energy("fit_s"), self.smoothness_s_weight))
        if self.smoothness_phi_weight > 0:
            en.append(Energy("fit_smoothness_phi", self._lin_energy("fit_phi"), self.smoothness_phi_weight))
        return cons, en

    # ------------------------------------------------------------------ outputs
    def target_value(self, X):
        """Target (13) in N*m: sum over vertices of (|sigma1| + |sigma2|) delta A (surface integral)."""
        s1, s2, d = self._get(X, "sigma1"), self._get(X, "sigma2"), self._get(X, "delta")
        return float(np.sum((np.abs(s1) + np.abs(s2)) * d * self.A)) * self.sigma_ref * self.L ** 2

    def residual_table(self, X, fams):
        """RMS residual per paper set C1..C8 (C3: 0 by construction; C7: nan when alignment is off) and per
        extra family."""
        table = {}
        for c in fams:
            phi, _ = c.fn(X)
            table[c.name] = float(np.sqrt(np.mean(phi * phi))) if phi.size else 0.0
        table["C3"] = 0.0
        table.setdefault("C7", float("nan"))
        return table


def optimize_shell(mesh: dict, boundary: dict, opts: ShellOptions = ShellOptions(), *, progress=None):
    """Section 4.1 form + stress optimization. Returns (StressField dict, metrics dict, history dict).

    ``mesh``: TriMesh record; ``boundary``: Boundary record; ``opts``: :class:`ShellOptions`.
    ``progress(k, info)`` is called after each guided projection step. History: {family: [rms per iteration]}.

    Phases (all within ``max_iterations`` steps; docs/shell.md 'Stopping rule and step control'):

    1. ``soft``: at most ``soft_support_iterations`` steps with the fixed support heights as the weighted family
       ``fixed_z``; it ends early when the stopping rule holds;
    2. ``exact``: the fixed heights are set to their given values and eliminated from the unknowns (held exactly,
       as are the three phi pins in every phase) until the stopping rule holds or the budget is spent.

    With ``alignment_continuation`` a first phase without (9) comes before these.
    """
    t0 = time.perf_counter()
    prob = ShellProblem(mesh, boundary, opts)
    var = prob.variables()
    cons, en = prob.families()
    t_setup = time.perf_counter() - t0
    held_pins = prob.off["phi"] + prob.pin_idx
    held_exact = np.r_[held_pins, prob.off["s"] + prob.fixed_idx]
    z_fixed = (prob.z_mesh[prob.fixed_idx] - prob.z_offset) / prob.L
    phases = []  # (name, families, held variable indices, max steps)
    budget = prob.max_iterations
    if prob.align_curvature and prob.alignment_continuation:
        phases.append(("unaligned", [c for c in cons if c.name not in ("C7", "C7_boundary")], held_exact, budget))
    if prob.fixed_idx.size and prob.soft_support_iterations > 0:
        phases.append(("soft", cons, held_pins, prob.soft_support_iterations))
    phases.append(("exact", cons, held_exact, budget))
    X = var.x0.copy()
    hist, iters, solve_time, res, phase_log, last_change = {}, 0, 0.0, None, [], float("nan")
    solver = _StepSolver(prob)
    for i, (pname, pcons, held, max_iter) in enumerate(phases):
        X = X.copy()
        X[prob.off["phi"] + prob.pin_idx] = 0.0
        if pname != "soft":
            X[prob.off["s"] + prob.fixed_idx] = z_fixed  # exact from here on
        max_iter = min(max_iter, budget - iters)
        if max_iter <= 0 and i < len(phases) - 1:
            continue
        res, h = _run_phase(prob, solver, pcons, en, X, held, progress, iters, max(max_iter, 0))
        n_before = len(next(iter(hist.values()))) if hist else 0
        for name, vals in h.items():
            vals = vals if i == 0 else vals[1:]  # a later phase's entry 0 repeats the previous phase's last
            hist.setdefault(name, [float("nan")] * n_before).extend(vals)
        for name in hist:
            if name not in h:  # a family absent in this phase
                hist[name].extend([float("nan")] * (len(h["C1"]) - (1 if i else 0)))
        if res.iterations == 0 and phase_log:
            res.target_change = last_change
        last_change = res.target_change
        X, iters, solve_time = res.X, iters + res.iterations, solve_time + res.time_s
        phase_log.append({"phase": pname, "iterations": res.iterations, "converged": res.converged,
                          "target_n_m": float(prob.target_value(X)), "weight_factors": res.weight_factors,
                          "alpha_floor": res.alpha_floor, "alpha_floor_step": res.alpha_floor_step})
    field, extra = shell_field(prob, X)
    table = prob.residual_table(X, cons)
    fixed_err = (float(np.abs(field["V"][prob.fixed_idx, 2] - prob.z_mesh[prob.fixed_idx]).max())
                 if prob.fixed_idx.size else 0.0)
    worst = max(((k, v) for k, v in table.items() if k not in PULL_FAMILIES and np.isfinite(v)), key=lambda kv: kv[1])
    metrics = {
        "vertices": int(prob.n), "faces": len(prob.F), "variables": int(prob.N),
        "constraints": int(sum(c.fn(X)[0].size for c in cons)), "iterations": int(iters),
        "max_iterations": int(prob.max_iterations), "converged": bool(res.converged),
        "reason": "converged" if res.converged else res.reason,
        "time_s": time.perf_counter() - t0, "solve_time_s": solve_time, "setup_time_s": t_setup,
        "backend": solver.name, "target_n_m": field["target"], "member_mass_kg": field["member_mass_kg"],
        "rms": table, "max_rms_residual": float(worst[1]), "worst_family": worst[0],
        "target_last_change_rel": res.target_change, "tol": prob.tol, "alignment_tol": prob.alignment_tol,
        "target_rtol": prob.target_rtol,
        "above_tol": {k: v for k, v in table.items()
                      if k in hist and k not in PULL_FAMILIES and np.isfinite(v) and v >= prob.family_tol(k)},
        "support_height_error_m": fixed_err, "phases": phase_log,
    }
    metrics.update(extra)
    return field, _json_safe(metrics), hist


def _json_safe(v):
    """NaN -> None (JSON has no NaN): e.g. the C7 residual when alignment is off."""
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_json_safe(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


class _StepSolver:
    """Solves the normal equations A x = b of one guided projection step with some variables held at given values,
    by block elimination.

    Every family except C1, C2 (s_d = D_d s, phi_d = D_d phi) and the energies on nodal s, phi (fit smoothness,
    reference) involves the variables of one vertex only, so with u = (s, phi) nodal (2n unknowns) and a = the 17
    per-vertex auxiliaries, A = [[A_uu, A_ua], [A_au, A_aa]] with A_aa block diagonal (n blocks 17 x 17). Then
    a = A_aa^-1 (b_a - A_au u) and the Schur complement S = A_uu - A_ua A_aa^-1 A_au (2n x 2n, sparse) gives
    S u = b_u - A_ua A_aa^-1 b_a: the same step as the full solve, with one small banded Cholesky factorization
    (nodes.solver.linalg.BandedBackend, RCM ordering; S has a narrow band) and
    batched 17 x 17 inverses instead of a factorization of the full 19n system. A_ua couples vertex v's auxiliaries
    only to the nodal unknowns of its fit stencil (C1, C2), so S = A_uu - sum_v G_v P_v G_v^T with G_v the dense
    (stencil rows x coupled components) block of A_ua and P_v the matching part of A_aa^-1: batched small products
    and one scatter into S's fixed pattern (:meth:`_analyze_pattern`). Held variables (nodal only) are
    eliminated: their columns move to the right-hand side. If A_aa is not block diagonal (a family coupling
    auxiliaries of different vertices) the full system (without the held columns) is factorized instead."""

    def __init__(self, prob: ShellProblem):
        from nodes.solver import make_backend

        n, N = prob.n, prob.N
        self.n, self.N = n, N
        comp, vtx = np.empty(N, np.int64), np.empty(N, np.int64)
        for c, name in enumerate(NAMES):
            o = prob.off[name]
            comp[o:o + n], vtx[o:o + n] = c, np.arange(n)
        self.na = len(NAMES) - 2
        self.aux = comp >= 2
        self.vtx, self.acomp = vtx, comp - 2
        self.u_idx = np.r_[prob.off["s"] + np.arange(n), prob.off["phi"] + np.arange(n)]
        self.upos = np.full(N, -1, np.int64)
        self.upos[self.u_idx] = np.arange(2 * n)
        self.a_idx = np.stack([prob.off[name] + np.arange(n) for name in NAMES[2:]], 1)  # (n, na)
        self.be = make_backend("banded")
        self.name = "schur+" + self.be.name
        self.block = True
        self._pattern = None

    def solve(self, A, b, X, held):
        """x minimizing the step's quadratic with x[held] = X[held]."""
        if self.block:
            try:
                return self._solve_block(A, b, X, held)
            except _NotBlockDiagonal:
                self.block, self.name = False, self.be.name
        free = np.ones(self.N, bool)
        free[held] = False
        A = sp.csr_matrix(A)
        x = X.copy()
        rhs = b[free] - A[free][:, held] @ X[held]
        self.be.factorize(A[free][:, free].tocsc())
        x[free] = self.be.solve(rhs)
        return x

    def _solve_block(self, A, b, X, held):
        n = self.n
        A = sp.csr_matrix(A)
        A.sum_duplicates()
        pat = self._pattern
        if pat is None or not (np.array_equal(pat["indptr"], A.indptr) and np.array_equal(pat["indices"], A.indices)):
            pat = self._analyze_pattern(A)
        v = A.data
        na, r, k = self.na, pat["r_max"], pat["used"]
        B = np.bincount(pat["b_pos"], weights=v[pat["aa"]], minlength=n * na * na).reshape(n, na, na)
        Binv = np.linalg.inv(B)
        Binv = 0.5 * (Binv + np.swapaxes(Binv, 1, 2))
        # A_ua per vertex as a dense (r_max, |used|) block G_v: rows = the nodal unknowns coupled to vertex v's
        # auxiliaries, columns = the auxiliary components that couple at all (C1, C2: the derivative variables)
        G = np.zeros(n * r * len(k))
        G[pat["ua_pos"]] = v[pat["ua"]]
        G = G.reshape(n, r, len(k))
        Pk = Binv[:, k][:, :, k]
        W = G @ Pk  # (n, r, |used|): the blocks of A_ua A_aa^-1 restricted to the used columns
        T = W @ np.swapaxes(G, 1, 2)  # (n, r, r): per-vertex terms of A_ua A_aa^-1 A_au
        S_data = np.bincount(pat["s_pos"], weights=np.concatenate([v[pat["uu"]], -T.ravel()[pat["t_valid"]]]),
                             minlength=pat["s_nnz"])
        S = sp.csr_matrix((S_data, pat["s_indices"], pat["s_indptr"]), shape=(2 * n, 2 * n))
        ba = b[self.a_idx]  # (n, na)
        # rhs = b_u - A_ua A_aa^-1 b_a: each vertex adds G_v Pk (Binv b_a restricted) to its rows
        wb = np.einsum("vrk,vk->vr", G, np.einsum("vkl,vl->vk", Binv[:, k, :], ba))
        rhs = b[self.u_idx] - np.bincount(pat["rows"], weights=wb.ravel(), minlength=2 * n + 1)[:2 * n]
        u = X[self.u_idx].copy()
        hpos = self.upos[held]
        if np.any(hpos < 0):
            raise ValueError("only nodal variables (s, phi) can be held")
        free = np.ones(2 * n, bool)
        free[hpos] = False
        if hpos.size:
            rhs = rhs - S[:, hpos] @ u[hpos]
        self.be.factorize(S[free][:, free].tocsc())
        u[free] = self.be.solve(rhs[free])
        # a = A_aa^-1 (b_a - A_au u), A_au u = G_v^T u[rows_v] in the used components
        gu = np.einsum("vrk,vr->vk", G, np.r_[u, 0.0][pat["rows"].reshape(n, r)])
        a = np.einsum("vkl,vl->vk", Binv, ba) - np.einsum("vkl,vl->vk", Binv[:, :, k], gu)
        x = np.empty(self.N)
        x[self.u_idx] = u
        x[self.a_idx] = a
        return x

    def _analyze_pattern(self, A):
        """Index maps of A's stored entries (CSR, canonical) into the blocks A_aa (n dense na x na blocks), A_ua (n
        dense r_max x |used| blocks G_v) and A_uu, and of the Schur complement's entries into its CSR data; kept
        while A's sparsity pattern stays the same (it does within a phase)."""
        n, na = self.n, self.na
        i = np.repeat(np.arange(A.shape[0]), np.diff(A.indptr))
        j = A.indices
        ai, aj = self.aux[i], self.aux[j]
        aa = np.flatnonzero(ai & aj)
        if np.any(self.vtx[i[aa]] != self.vtx[j[aa]]):
            raise _NotBlockDiagonal
        uu = np.flatnonzero(~ai & ~aj)
        ua = np.flatnonzero(~ai & aj)
        ur, vv, comp = self.upos[i[ua]], self.vtx[j[ua]], self.acomp[j[ua]]
        used = np.unique(comp)
        cpos = np.full(na, -1, np.int64)
        cpos[used] = np.arange(len(used))
        # local row index of each (vertex, nodal row) pair; rows_v padded with the dummy row 2n
        key, inv = np.unique(vv * (2 * n) + ur, return_inverse=True)
        kv = key // (2 * n)
        start = np.searchsorted(kv, np.arange(n))
        loc = np.arange(len(key)) - start[kv]
        r_max = int(loc.max(initial=-1)) + 1
        rows = np.full((n, max(r_max, 1)), 2 * n, np.int64)
        rows[kv, loc] = key % (2 * n)
        r_max = rows.shape[1]
        ua_pos = (vv * r_max + loc[inv]) * len(used) + cpos[comp]
        # Schur complement pattern: A_uu entries and the per-vertex r_max x r_max products
        valid = rows < 2 * n
        pv, pr, pc = np.nonzero(valid[:, :, None] & valid[:, None, :])
        t_valid = (pv * r_max + pr) * r_max + pc
        srow = np.r_[self.upos[i[uu]], rows[pv, pr]]
        scol = np.r_[self.upos[j[uu]], rows[pv, pc]]
        skey, s_pos = np.unique(srow * (2 * n) + scol, return_inverse=True)
        self._pattern = pat = {
            "indptr": A.indptr.copy(), "indices": A.indices.copy(), "aa": aa,
            "b_pos": (self.vtx[i[aa]] * na + self.acomp[i[aa]]) * na + self.acomp[j[aa]],
            "uu": uu, "ua": ua, "ua_pos": ua_pos, "used": used, "r_max": r_max, "rows": rows.ravel(),
            "t_valid": t_valid, "s_pos": s_pos, "s_nnz": len(skey), "s_indices": skey % (2 * n),
            "s_indptr": np.r_[0, np.cumsum(np.bincount(skey // (2 * n), minlength=2 * n))]}
        return pat


class _NotBlockDiagonal(Exception):
    pass


#: step control of :func:`_run_phase`: the step length alpha is halved (down to ALPHA_MIN) after a step that
#: multiplied the weighted constraint merit by more than GROWTH, and grows by ALPHA_UP (up to 1) after RECOVER
#: consecutive steps that decreased it
ALPHA_MIN, GROWTH, ALPHA_UP, RECOVER = 0.25, 1.0, 1.5, 3

#: weight continuation of :func:`_run_phase`: a family above its bound whose RMS is still above STALL times its value
#: ``continuation_interval`` steps before has its weight multiplied by BUMP
STALL, BUMP = 0.9, 2.0

#: step floor of :func:`_run_phase` once the continuation is spent (a stalled family at its largest factor): the
#: stall is then the step's 2-cycle, not a weak weight, and the floor ALPHA_MIN is halved once, to ALPHA_MIN_SPENT
ALPHA_MIN_SPENT = 0.125


def _continue_weights(prob, sys_, families, K, fmax):
    """Weight continuation: doubles (BUMP) the weight of each family above its stopping bound whose RMS is above
    STALL times its value K evaluations before, up to fmax times its weight.

    Returns (changed, spent): whether a weight changed, and whether a stalled family is already at fmax."""
    hist = sys_.hist
    stalled = [c for c in families if len(hist[c]) > K and hist[c][-1] >= prob.family_tol(c)
               and hist[c][-1] > STALL * hist[c][-1 - K]]
    bump = [c for c in stalled if sys_.scale[c] < fmax]
    if bump:
        sys_.rescale({c: min(fmax, BUMP * sys_.scale[c]) for c in bump})
    return bool(bump), len(bump) < len(stalled)


def _run_phase(prob, solver, cons, en, X0, held, progress, k0, max_iter):
    """Guided projection steps with the stacked families, some variables held exactly, a step-length control and
    the stopping rule.

    Step: X* minimizes sum_c w_c |H_c X - r_c|^2 + sum_e w_e |K_e X - s_e|^2 + eps^2 |X - X_n|^2 (the guided
    projection step of :mod:`nodes.solver.gp`, the energies' rows rebuilt at X_n) over X with X[held] = X_n[held];
    X_{n+1} = X_n + alpha (X* - X_n). alpha starts at 1 and is halved (to at least ALPHA_MIN) whenever the
    weighted constraint merit m = sum_c w_c |phi_c|^2 grows by more than GROWTH in a step (the full Gauss-Newton
    steps of the plain iteration 2-cycled on free-edge corners: trapezoid with one free edge, C8 4e-2 after 150
    steps); after RECOVER steps in a row that decrease m it grows again by ALPHA_UP.

    Weight continuation (penalty continuation): every ``continuation_interval`` steps (not while C7's weight is
    ramped up), each family above its stopping bound whose RMS did not fall below STALL times its value of that many
    steps before has its weight multiplied by BUMP, up to ``continuation_max_factor`` times its value (the user's
    ``handles`` excepted). The factors start at 1 in every phase and are returned as ``weight_factors``.

    Step floor: once a stalled family is already at ``continuation_max_factor`` (the continuation is spent; on
    random shells with a free edge C5 then 2-cycled at alpha = ALPHA_MIN, its RMS alternating between 6e-3 and 1e-2),
    the floor of alpha is lowered once from ALPHA_MIN to ALPHA_MIN_SPENT for the rest of the phase (returned as
    ``alpha_floor`` and ``alpha_floor_step``; a floor of 1/16 from the start left 8 of 40 random shells unconverged
    instead of 3).

    Stopping rule: every constraint family's RMS (the user's ``handles`` excepted: a pull, met as far as the other
    families allow) below ``tol`` and the relative change of the target (13),
    divided by alpha, below ``target_rtol`` in each of the last two steps; never while C7's weight is still ramped up
    (step < ``alignment_ramp_iterations``, counted over all phases)."""
    from types import SimpleNamespace

    sys_ = _NormalEquations(prob, cons, en)
    hist = sys_.hist
    cnames = [c.name for c in cons]
    t0 = time.perf_counter()
    X = np.array(X0, dtype=np.float64)

    m0 = sys_.constraints(X, k0)
    targets = [prob.target_value(X)]
    changes = []
    alpha, good, floor, floor_at = 1.0, 0, ALPHA_MIN, None
    reason, converged, k, bumped_at = "max_iterations", False, 0, 0
    K, fmax = prob.continuation_interval, prob.continuation_max_factor
    bounded = [c for c in cnames if c not in PULL_FAMILIES]
    for k in range(1, max_iter + 1):
        A, b = sys_.normal_equations(X, k)
        Xs = solver.solve(A, b, X, held)
        if not np.all(np.isfinite(Xs)):
            raise FloatingPointError(f"shell guided projection: non-finite iterate at step {k0 + k}")
        a_used = alpha
        Xn = X + alpha * (Xs - X) if alpha < 1.0 else Xs
        step = float(np.linalg.norm(Xn - X))
        X = Xn
        m1 = sys_.constraints(X, k0 + k)
        if m1 > GROWTH * m0 and m1 > prob.tol ** 2 * sys_._rows_all:
            alpha, good = max(floor, 0.5 * alpha), 0
        else:
            good += 1
            if good >= RECOVER and alpha < 1.0:
                alpha, good = min(1.0, ALPHA_UP * alpha), 0
        m0 = m1
        targets.append(prob.target_value(X))
        changes.append(abs(targets[-1] - targets[-2]) / max(abs(targets[-1]), 1e-300) / a_used)
        if progress is not None:
            progress(k0 + k, {"rms": {name: h[-1] for name, h in hist.items() if h}, "step": step,
                              "time_s": time.perf_counter() - t0, "alpha": a_used, "target": targets[-1]})
        ramping = "C7" in cnames and k0 + k < prob.alignment_ramp_iterations  # C7's weight still growing
        if K > 0 and not ramping and k - bumped_at >= K:
            changed, spent = _continue_weights(prob, sys_, bounded, K, fmax)
            if spent and floor > ALPHA_MIN_SPENT:
                floor = ALPHA_MIN_SPENT
                alpha, floor_at = min(alpha, floor), k0 + k
            if changed:
                m0, bumped_at = sys_.merit(k0 + k), k
        if (not ramping and all(hist[c][-1] < prob.family_tol(c) for c in bounded) and len(changes) >= 2
                and max(changes[-2:]) <= prob.target_rtol):
            reason, converged = "converged", True
            break
    sys_.energies(X, max_iter + 1)  # record the energies at the final iterate
    res = SimpleNamespace(X=X, iterations=k if max_iter else 0, reason=reason, converged=converged,
                          time_s=time.perf_counter() - t0, target_change=changes[-1] if changes else float("nan"),
                          weight_factors={c: f for c, f in sys_.scale.items() if f != 1.0}, alpha_floor=floor,
                          alpha_floor_step=floor_at)
    return res, hist


class _NormalEquations:
    """A = sum_c w_c H_c^T H_c + sum_e w_e K_e^T K_e + eps^2 I and b = sum_c w_c H_c^T r_c + sum_e w_e K_e^T s_e +
    eps^2 X_n of one guided projection step (:mod:`nodes.solver.gp`), with the parts of the linear families (C1, C2,
    fixed_z, free_edge, pin_phi, handles: constant H and r) and of the linear energies (fit smoothness, reference)
    summed once; only the nonlinear families and the target's IRLS rows are rebuilt per step. ``hist`` holds the
    unweighted RMS of every family and energy per evaluation (the form of Fig. 13). ``scale`` holds the weight
    continuation's factor of every family (:meth:`rescale`)."""

    def __init__(self, prob: ShellProblem, cons, energies):
        self.prob, self.N = prob, prob.N
        self.lin = [c for c in cons if c.name in prob._linear]
        self.nonlin = [c for c in cons if c.name not in prob._linear]
        self.en_var = [e for e in energies if e.name == "target"]
        self.en_const = [e for e in energies if e.name != "target"]
        self.hist = {c.name: [] for c in cons}
        self.hist.update({e.name: [] for e in energies})
        self.scale = {c.name: 1.0 for c in cons}
        self._sq = {}
        A = sp.csr_matrix((self.N, self.N))
        b = np.zeros(self.N)
        self._lin_var = []  # linear families with a weight that changes with the step: (family, J^T J, J^T b)
        for c in self.lin:
            Jc, bc = prob._linear[c.name]
            if callable(c.weight):
                self._lin_var.append((c, (Jc.T @ Jc).tocsr(), Jc.T @ bc))
                continue
            w = _w(c.weight)
            A = A + w * (Jc.T @ Jc)
            b = b + w * (Jc.T @ bc)
        self._ek = []
        for e in self.en_const:
            K, sv = e.fn(None, 0)
            K = sp.csr_matrix(K)
            w = _w(e.weight)
            A = A + w * (K.T @ K)
            b = b + w * (K.T @ np.asarray(sv, dtype=np.float64))
            self._ek.append((e.name, K, np.asarray(sv, dtype=np.float64)))
        self.A0 = (A + prob.damping ** 2 * sp.identity(self.N, format="csr")).tocsr()
        self.b0 = b
        self.rows = sum(prob._linear[c.name][0].shape[0] for c in self.lin)
        self._nl = None

    def weight(self, c, k):
        """Weight of family c at step k, with its continuation factor."""
        return _w(c.weight, k) * self.scale[c.name]

    def rescale(self, factors):
        """Set the continuation factors {family: factor}; the constant linear families' parts of A0, b0 follow."""
        for c in self.lin:
            f = factors.get(c.name)
            if f is None or callable(c.weight):
                continue
            Jc, bc = self.prob._linear[c.name]
            dw = _w(c.weight) * (f - self.scale[c.name])
            self.A0 = (self.A0 + dw * (Jc.T @ Jc)).tocsr()
            self.b0 = self.b0 + dw * (Jc.T @ bc)
        self.scale.update(factors)

    def merit(self, k):
        """Weighted constraint merit sum_c w_c |phi_c|^2 at the iterate of the last :meth:`constraints` call."""
        return sum(self.weight(c, k) * self._sq[c.name] for c in self.lin + self.nonlin)

    def constraints(self, X, k=0):
        """Weighted constraint merit sum_c w_c |phi_c(X)|^2 at step k; records the RMS per family; keeps the
        nonlinear residuals and Jacobians, and k, for the next step."""
        nl, rows = [], self.rows
        for c in self.lin:
            Jc, bc = self.prob._linear[c.name]
            r = Jc @ X - bc
            self.hist[c.name].append(float(np.sqrt(np.mean(r * r))) if r.size else 0.0)
            self._sq[c.name] = float(r @ r)
        for c in self.nonlin:
            r, Jc = c.fn(X)
            self.hist[c.name].append(float(np.sqrt(np.mean(r * r))) if r.size else 0.0)
            self._sq[c.name] = float(r @ r)
            nl.append((c, r, sp.csr_matrix(Jc)))
            rows += r.size
        self._nl, self._rows_all, self._k = nl, rows, k
        return self.merit(k)

    def energies(self, X, k):
        out = []
        for name, K, sv in self._ek:
            r = K @ X - sv
            self.hist[name].append(float(np.sqrt(np.mean(r * r))) if r.size else 0.0)
        for e in self.en_var:
            K, sv = e.fn(X, k)
            K = sp.csr_matrix(K)
            r = K @ X - sv
            self.hist[e.name].append(float(np.sqrt(np.mean(r * r))) if r.size else 0.0)
            out.append((_w(e.weight, k), K, np.asarray(sv, dtype=np.float64)))
        return out

    def normal_equations(self, X, k):
        """(A, b) of the step from X (after :meth:`constraints` was called at X)."""
        A, b = self.A0, self.b0 + self.prob.damping ** 2 * X
        for c, JtJ, Jtb in self._lin_var:
            w = self.weight(c, k)
            A = A + w * JtJ
            b = b + w * Jtb
        # the nonlinear families and the target's rows stacked with sqrt(weight): one product J^T J per step
        rows, rhs = [], []
        for c, r, Jc in self._nl:
            w = self.weight(c, self._k)  # the weights of the constraints() call (its step count spans the phases)
            if w > 0 and r.size:
                rows.append(math.sqrt(w) * Jc)
                rhs.append(math.sqrt(w) * (Jc @ X - r))
        for w, K, sv in self.energies(X, k):
            if w > 0 and sv.size:
                rows.append(math.sqrt(w) * K)
                rhs.append(math.sqrt(w) * sv)
        if rows:
            J = sp.vstack(rows, format="csr")
            Jt = J.T.tocsr()
            A = A + Jt @ J
            b = b + Jt @ np.concatenate(rhs)
        return A.tocsr(), b


def _w(weight, k=0):
    return float(weight(k) if callable(weight) else weight)


def stacked_families(cons, energies):
    """One Constraint and one Energy stacking all families with sqrt(weight)-scaled rows (the same least-squares
    step as passing them separately, with one sparse product per iteration instead of one per family), plus a
    per-family history {name: [unweighted rms per iteration]} filled as the solver evaluates them."""
    hist = {c.name: [] for c in cons}
    hist.update({e.name: [] for e in energies})

    def cfn(X):
        phis, Js = [], []
        for c in cons:
            phi, J = c.fn(X)
            hist[c.name].append(float(np.sqrt(np.mean(phi * phi))) if phi.size else 0.0)
            w = math.sqrt(float(c.weight(0) if callable(c.weight) else c.weight))
            phis.append(w * phi)
            Js.append(w * sp.csr_matrix(J))
        return np.concatenate(phis), sp.vstack(Js, format="csr")

    def efn(X, k):
        Ks, ss = [], []
        for e in energies:
            K, s = e.fn(X, k)
            K = sp.csr_matrix(K)
            r = K @ X - s
            hist[e.name].append(float(np.sqrt(np.mean(r * r))) if r.size else 0.0)
            w = math.sqrt(float(e.weight(k) if callable(e.weight) else e.weight))
            Ks.append(w * K)
            ss.append(w * np.asarray(s, dtype=np.float64))
        return sp.vstack(Ks, format="csr"), np.concatenate(ss)

    return Constraint("stacked", cfn, 1.0), Energy("stacked_energy", efn, 1.0), hist


def shell_field(prob: ShellProblem, X: np.ndarray):
    """StressField record (SI units) from the optimized variables, plus summary metrics."""
    L, sref = prob.L, prob.sigma_ref
    g = {k: prob._get(X, k).copy() for k in NAMES}
    s_si = g["s"] * L + prob.z_offset
    V = np.c_[prob.V2 * L + prob.center, s_si]
    H = _sym(g["phi_xx"], g["phi_xy"], g["phi_yy"])
    # sort the principal stresses descending (sigma1 >= sigma2), carrying the eigenvectors along
    sw = g["sigma1"] < g["sigma2"]
    s1 = np.where(sw, g["sigma2"], g["sigma1"]) * sref
    s2 = np.where(sw, g["sigma1"], g["sigma2"]) * sref
    a1 = np.c_[g["a1_x"], g["a1_y"]]
    a2 = np.c_[g["a2_x"], g["a2_y"]]
    a1, a2 = np.where(sw[:, None], a2, a1), np.where(sw[:, None], a1, a2)
    sx, sy = g["s_x"], g["s_y"]

    def lift(a):
        v = np.c_[a, a[:, 0] * sx + a[:, 1] * sy]
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    dir1, dir2 = lift(a1), lift(a2)
    # principal curvatures from the fitted derivatives of the final s: shape operator I^-1 Hess(s) / delta
    I = _first_form(sx, sy)
    Hs = _sym(g["s_xx"], g["s_xy"], g["s_yy"])
    delta = np.sqrt(1 + sx * sx + sy * sy)
    kap, kvec = principal_frames(Hs / delta[:, None, None], I)
    k1dir = lift(kvec[:, :, 0])
    k2dir = lift(kvec[:, :, 1])
    cosang = np.abs(np.sum(dir1 * k1dir, 1))
    cosang2 = np.abs(np.sum(dir1 * k2dir, 1))
    ang = np.degrees(np.arccos(np.clip(np.maximum(cosang, cosang2), 0.0, 1.0)))
    target = prob.target_value(X)
    field = {
        "V": V, "F": prob.F.copy(), "phi": g["phi"] * sref * L * L, "hessian_phi": H * sref,
        "sigma1": s1, "sigma2": s2, "dir1": dir1, "dir2": dir2,
        "boundary_vertex": prob.boundary_vertex.copy(), "vertex_support": prob.support.astype(np.int8),
        "target": target, "member_mass_kg": prob.rho_steel / prob.f_allow * target,
        "kappa1": kap[:, 0] / L, "kappa2": kap[:, 1] / L, "kdir1": k1dir, "kdir2": k2dir,
        "alignment_deg": ang,
        "load_n_per_m2": (prob.q_plan_si + prob.p_surf_si * delta
                          + delta * member_load(s1, s2, prob.mu_si, prob.w_min_si, prob.irls_eps * sref * sref)[0]),
    }
    # alignment statistics where stresses and curvatures both have well-defined directions
    aniso_s = np.abs(s1 - s2) > 0.05 * np.abs(np.r_[s1, s2]).max()
    aniso_k = np.abs(kap[:, 0] - kap[:, 1]) > 0.05 * np.abs(kap).max()
    ok = aniso_s & aniso_k
    extra = {
        "alignment_mean_deg": float(ang.mean()), "alignment_p95_deg": float(np.percentile(ang, 95)),
        "alignment_mean_deg_anisotropic": float(ang[ok].mean()) if ok.any() else float("nan"),
        "alignment_p95_deg_anisotropic": float(np.percentile(ang[ok], 95)) if ok.any() else float("nan"),
        "sigma_min_n_per_m": float(s2.min()), "sigma_max_n_per_m": float(s1.max()),
        "rise_m": float(s_si.max() - s_si[prob.boundary_vertex].min()),
        "total_load_n": float(np.sum(field["load_n_per_m2"] * prob.A) * L * L),
    }
    return field, extra
