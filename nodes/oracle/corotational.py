"""Independent geometrically nonlinear 3D frame oracle (tests only): a corotational beam written as a
potential energy, Newton load stepping, and the load factor where the tangent stiffness loses
positive definiteness (limit or bifurcation point) along the fundamental path.

It shares nothing with :mod:`nodes.fem` / :mod:`nodes.stability` except the idea of the local axes.

Kinematics per element (nodes a, b; DOFs per node: translation u and a total rotation vector theta,
``R(theta) = exp([theta]_x)`` by Rodrigues' formula with power series of sin(t)/t and (1 - cos t)/t^2 in
``t^2 = theta . theta``, so that everything is complex-analytic):

* chord ``x_b - x_a``, length ``l``, unit ``e_x``; corotated frame: ``e_z = unit(e_x x r)``,
  ``e_y = e_z x e_x``, ``r`` the mean of both nodes' rotated initial ``e_y`` vectors;
* the node triads ``n_k = R(theta) E0_k`` (E0 the initial local axes); local end rotations relative to
  the corotated frame: ``rz = n_1 . e_y``, ``ry = -n_1 . e_z``, ``rx = (n_2 . e_z - n_3 . e_y) / 2``;
* energy ``EA/(2 L0) s^2 + GJ/(2 L0) (rx_b - rx_a)^2 + EI_z/L0 (2 rz_a^2 + 2 rz_a rz_b + 2 rz_b^2)
  + EI_y/L0 (same in ry)``: the Euler-Bernoulli element with zero end deflections in the corotated
  frame, with the shallow-arch axial stretch ``s = l - L0 + L0 (2 rz_a^2 - rz_a rz_b + 2 rz_b^2 + the
  same in ry) / 30`` (chord stretch plus the mean of 1/2 (v'^2 + w'^2) of the cubic deflection with those
  end slopes; Crisfield's local "shallow arch" element), which brings the beam-column effect inside each
  element.

Gradients by complex step (exact to round-off), Hessians by central differences of the gradients.
Measured: a pinned Euler column needs about 4 elements for 1 % (see tests/test_stability.py).
"""
from __future__ import annotations

import numpy as np

__all__ = ["CorotationalFrame"]


_FACT = np.cumprod(np.r_[1.0, np.arange(1, 30, dtype=np.float64)])   # n! for n = 0..29
_CA = np.array([(-1) ** k / _FACT[2 * k + 1] for k in range(10)])       # sin(t)/t = sum _CA[k] s^k
_CB = np.array([(-1) ** k / _FACT[2 * k + 2] for k in range(10)])       # (1 - cos t)/t^2


def _horner(c, s):
    out = np.full_like(s, c[-1])
    for ck in c[-2::-1]:
        out = out * s + ck
    return out


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1], a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _rotate(theta, v):
    """R(theta) v for arrays (..., 3) (Rodrigues: v + a theta x v + b theta x (theta x v), a = sin(t)/t,
    b = (1 - cos t)/t^2 as power series in t^2: complex-analytic, exact to round-off for |t| < 1)."""
    s = np.sum(theta * theta, axis=-1)[..., None]
    tv = _cross(theta, v)
    return v + _horner(_CA, s) * tv + _horner(_CB, s) * _cross(theta, tv)


def _unit(v):
    return v / np.sqrt(np.sum(v * v, axis=-1))[..., None]


class CorotationalFrame:
    """A rigid-jointed frame: ``V`` (nv,3) m, ``edges`` (m,2), sections ``A, Iy, Iz, J`` (m,) and ``E, G``;
    ``axes`` (m,3,3) initial local axes (rows e_x, e_y, e_z), e.g. :func:`nodes.fem.member_axes`' (the
    oracle only needs e_y, e_z orthogonal to the chord)."""

    def __init__(self, V, edges, A, Iy, Iz, J, E, G, axes):
        self.V = np.asarray(V, dtype=np.float64)
        self.edges = np.asarray(edges, dtype=np.int64)
        d = self.V[self.edges[:, 1]] - self.V[self.edges[:, 0]]
        self.L0 = np.linalg.norm(d, axis=1)
        self.E0 = np.asarray(axes, dtype=np.float64)
        self.EA = E * np.asarray(A) / self.L0
        self.GJ = G * np.asarray(J) / self.L0
        self.EIy = E * np.asarray(Iy) / self.L0
        self.EIz = E * np.asarray(Iz) / self.L0
        self.dofs = (6 * self.edges[:, :, None] + np.arange(6)[None, None, :]).reshape(-1, 12)

    def element_energy(self, q):
        """Strain energy (..., m) of the elements for element DOF vectors q (..., m, 12) (real or complex)."""
        Xa = self.V[self.edges[:, 0]]
        Xb = self.V[self.edges[:, 1]]
        xa, ta = Xa + q[..., 0:3], q[..., 3:6]
        xb, tb = Xb + q[..., 6:9], q[..., 9:12]
        d = xb - xa
        l = np.sqrt(np.sum(d * d, axis=-1))
        ex = d / l[..., None]
        e1, e2, e3 = self.E0[:, 0], self.E0[:, 1], self.E0[:, 2]
        n1a, n2a, n3a = _rotate(ta, e1), _rotate(ta, e2), _rotate(ta, e3)
        n1b, n2b, n3b = _rotate(tb, e1), _rotate(tb, e2), _rotate(tb, e3)
        r = 0.5 * (n2a + n2b)
        ez = _unit(_cross(ex, r))
        ey = _cross(ez, ex)

        def dot(u, v):
            return np.sum(u * v, axis=-1)

        rza, rzb = dot(n1a, ey), dot(n1b, ey)
        rya, ryb = -dot(n1a, ez), -dot(n1b, ez)
        rxa = 0.5 * (dot(n2a, ez) - dot(n3a, ey))
        rxb = 0.5 * (dot(n2b, ez) - dot(n3b, ey))
        # shallow-arch (von Karman) axial strain of the local element: chord stretch plus the mean of
        # 1/2 (v'^2 + w'^2) of the cubic deflection with end slopes (r_a, r_b): (2 r_a^2 - r_a r_b + 2 r_b^2)/30
        bow = (2 * rza**2 - rza * rzb + 2 * rzb**2 + 2 * rya**2 - rya * ryb + 2 * ryb**2) / 30.0
        stretch = (l - self.L0) + self.L0 * bow
        return (0.5 * self.EA * stretch ** 2 + 0.5 * self.GJ * (rxb - rxa) ** 2
                + self.EIz * (2 * rza**2 + 2 * rza * rzb + 2 * rzb**2)
                + self.EIy * (2 * rya**2 + 2 * rya * ryb + 2 * ryb**2))

    def element_gradient(self, q):
        """d energy / dq (..., m, 12) by complex step, the 12 directions in one batched evaluation."""
        h = 1e-30
        qc = np.repeat(q[..., None, :, :].astype(np.complex128), 12, axis=-3)   # (..., 12, m, 12)
        k = np.arange(12)
        qc[..., k, :, k] += 1j * h
        return np.moveaxis(self.element_energy(qc).imag / h, -2, -1)

    def element_hessian(self, q, h: float = 1e-6):
        """(m,12,12) by central differences of the complex-step gradients (symmetrized)."""
        dq = np.zeros((2, 12) + q.shape)
        k = np.arange(12)
        dq[0, k, :, k] = h
        dq[1, k, :, k] = -h
        g = self.element_gradient(q[None, None] + dq)                  # (2,12,m,12)
        H = np.moveaxis((g[0] - g[1]) / (2 * h), 0, -1)                # (m,12,12): H[e, i, k]
        return 0.5 * (H + np.transpose(H, (0, 2, 1)))

    def internal_force(self, U):
        """Global internal force vector (6 nv,) of the global displacement vector U (6 nv,)."""
        g = self.element_gradient(U[self.dofs])
        return np.bincount(self.dofs.ravel(), weights=g.ravel(), minlength=U.size)

    def tangent(self, U):
        """Dense global tangent stiffness (6 nv, 6 nv)."""
        H = self.element_hessian(U[self.dofs])
        n = U.size
        K = np.zeros((n, n))
        np.add.at(K, (self.dofs[:, :, None], self.dofs[:, None, :]), H)
        return K

    def load_stepping(self, F, free, steps, tol: float = 1e-9, max_newton: int = 30):
        """Newton load stepping on the load factors ``steps`` (ascending) for the load vector F (6 nv,);
        ``free`` the free DOFs. Returns a list of ``(lam, U, min_eig)``: at each converged step the
        smallest eigenvalue of the tangent on the free DOFs (Jacobi-scaled); stops at the first step
        where Newton fails."""
        U = np.zeros(F.size)
        out = []
        for lam in steps:
            ok = False
            for _ in range(max_newton):
                r = lam * F[free] - self.internal_force(U)[free]
                K = self.tangent(U)[np.ix_(free, free)]
                du = np.linalg.solve(K, r)
                U[free] += du
                if np.abs(du).max() <= tol * max(np.abs(U).max(), 1e-12):
                    ok = True
                    break
            if not ok:
                break
            K = self.tangent(U)[np.ix_(free, free)]
            d = 1.0 / np.sqrt(np.abs(np.diag(K)))
            out.append((lam, U.copy(), float(np.linalg.eigvalsh(K * d[:, None] * d[None, :])[0])))
        return out
