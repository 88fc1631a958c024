"""AiryStrip: the piecewise-linear Airy potential just outside the domain (section 2.3 step 1, Fig. 5b).

Conventions (checked in tests/test_airy.py):

* J = [[0, -1], [1, 0]] is the counter-clockwise 90° rotation; the polygon is counter-clockwise.
* Equ. (5): ∇²φ = Ŝ = Jᵀ S J with S the stress tensor (tension positive). Along the boundary,
  traversed counter-clockwise with outward normal n = -J τ, the traction t = S n satisfies
  d(∇φ)/ds = J t. A point load f_j at vertex v_j therefore makes ∇φ jump by J f_j:

      ∇φʲ = ∇φʲ⁻¹ + J f_j,     φʲ(x) = <∇φʲ, x> + γ_j on the strip of edge j = (v_j, v_{j+1}),

  with ∇φ⁰ = 0, γ_0 = 0 and continuity φʲ⁻¹(v_j) = φʲ(v_j), i.e. γ_j = γ_{j-1} - <J f_j, v_j>.
* Going once around, the gradient closes up iff the net force vanishes, and the value closes up iff
  the net moment vanishes (the mismatch φⁿ⁻¹(v_0) - φ⁰(v_0) equals Σ v_i × f_i).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nodegraph.errors import NodeError
from nodegraph.node import Input, Node, Output
from nodegraph.options import option

__all__ = ["AiryStrip", "AiryStripOptions", "EquilibriumError", "J", "airy_strip", "strip_boundary_data"]

J = np.array([[0.0, -1.0], [1.0, 0.0]])


class EquilibriumError(ValueError):
    """The boundary loads are not in equilibrium; ``residual`` = [fx, fy, moment]."""

    def __init__(self, message: str, residual):
        super().__init__(message)
        self.residual = residual


def load_residual(polygon: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """[net fx, net fy (N), net moment about the polygon's vertex centroid (N*m, +z counter-clockwise)]."""
    P = np.asarray(polygon, dtype=np.float64)
    Fo = np.asarray(forces, dtype=np.float64)
    r = P - P.mean(axis=0)
    net = Fo.sum(axis=0)
    return np.array([net[0], net[1], float(np.sum(r[:, 0] * Fo[:, 1] - r[:, 1] * Fo[:, 0]))])


@dataclass(frozen=True)
class AiryStripOptions:
    """Settings of :func:`airy_strip` (the AiryStrip node's parameters)."""

    rel_tol: float = option(1e-6, min=0.0, unit="1",
                            doc="equilibrium tolerance relative to the sum of |f_i| (moment: times the span)")


def airy_strip(polygon, forces, opts: AiryStripOptions = AiryStripOptions()) -> dict:
    """AiryStrip record (nodes/records.py) from a counter-clockwise polygon (n,2) in m and vertex forces
    (n,2) in N. Raises :class:`EquilibriumError` (stating the residual) if the loads are not in
    equilibrium: |net force| > rel_tol Σ|f| or |net moment| > rel_tol Σ|f| · span (rel_tol: ``opts``)."""
    rel_tol = opts.rel_tol
    P = np.asarray(polygon, dtype=np.float64)
    Fo = np.asarray(forces, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 2 or Fo.shape != P.shape:
        raise ValueError(f"polygon and forces must both be (n, 2); got {P.shape} and {Fo.shape}")
    res = load_residual(P, Fo)
    scale = float(np.linalg.norm(Fo, axis=1).sum())
    span = float(np.hypot(*np.ptp(P, axis=0)))
    if scale == 0.0:
        raise EquilibriumError("all boundary forces are zero: there is nothing to carry", res)
    if np.hypot(res[0], res[1]) > rel_tol * scale or abs(res[2]) > rel_tol * scale * span:
        raise EquilibriumError(
            f"boundary loads are not in equilibrium: net force ({res[0]:.6g}, {res[1]:.6g}) N, net moment "
            f"{res[2]:.6g} N*m about the vertex centroid (tolerance {rel_tol:g} of the total {scale:.6g} N)", res)
    JF = Fo @ J.T  # row i = J f_i
    jf = JF.copy()
    jf[0] = 0.0  # the recursion starts at edge 0 with grad 0; f_0 closes the loop
    grad = np.cumsum(jf, axis=0)
    gamma = -np.cumsum(np.sum(jf * P, axis=1))
    phi_vertex = np.sum(grad * P, axis=1) + gamma  # φ^j(v_j) = φ^{j-1}(v_j)
    return {"polygon": P, "grad": grad, "gamma": gamma, "phi_vertex": phi_vertex,
            "equilibrium_residual": [float(x) for x in res],
            "closure_gradient": (grad[-1] + JF[0]).tolist(),
            "closure_value": float(np.dot(grad[-1], P[0]) + gamma[-1])}


def strip_boundary_data(strip: dict, V2: np.ndarray, vertex_edge: np.ndarray, vertex_corner=None):
    """φ of the strip at boundary points V2 (k,2) lying on polygon edges ``vertex_edge`` (k,), and the
    strip gradient ∇φʲ there (k,2). At a corner both adjacent strips agree on φ."""
    e = np.asarray(vertex_edge, dtype=np.int64)
    g = np.asarray(strip["grad"])[e]
    phi = np.sum(g * np.asarray(V2)[:, :2], axis=1) + np.asarray(strip["gamma"])[e]
    return phi, g


class AiryStrip(Node):
    type_id = "AiryStrip"
    version = 1
    doc = """Piecewise-linear Airy potential just outside the domain from boundary forces in equilibrium
    (paper section 2.3 step 1, Fig. 5b): one linear function per polygon edge with
    grad_j = grad_{j-1} + J f_j (J: counter-clockwise 90° rotation), matching values at the vertices."""
    inputs = {"boundary": Input("Boundary", "boundary polygon with forces (has_forces true)")}
    outputs = {"strip": Output("AiryStrip", "gradients grad (N), offsets gamma (N*m), phi at the vertices")}
    options = AiryStripOptions

    def run(self, ctx, boundary, opts):
        if not boundary.get("has_forces", False):
            raise NodeError("the boundary has no forces: AiryStrip needs a 2D load case (BoundaryInput 'forces')",
                            input="boundary")
        try:
            strip = airy_strip(boundary["polygon"], boundary["forces"], opts)
        except EquilibriumError as e:
            raise NodeError(str(e), input="boundary") from None
        r = strip["equilibrium_residual"]
        return {"strip": strip}, {"net_force_N": float(np.hypot(r[0], r[1])), "net_moment_Nm": abs(r[2]),
                                  "max_abs_grad_N": float(np.abs(strip["grad"]).max())}
