"""Seeded random 2D truss cases for the tests (imported by tests/test_truss2d.py, tests/test_quad.py):
4-16 vertex polygons, convex and non-convex, with one to three nearly straight corners (170-179 deg),
often a short edge (a cut corner), spans 10-60 m, and random self-equilibrated loads at some of the
vertices (always at the straightest corner)."""
from __future__ import annotations

import numpy as np
import shapely


def _turning_deg(P):
    e1, e2 = P - np.roll(P, 1, axis=0), np.roll(P, -1, axis=0) - P
    return np.degrees(np.arctan2(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0], np.sum(e1 * e2, axis=1)))


def random_truss_case(seed: int, n_max: int = 16, span: tuple = (10.0, 60.0)):
    """(polygon (k,2) m counter-clockwise, forces (k,2) N: zero net force and moment, info dict with
    convex: bool and turning_deg (k,): 180 deg minus the interior angle, negative at re-entrant corners)."""
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        convex = bool(rng.random() < 0.5)
        k0 = int(rng.integers(3, n_max - 2))
        th = np.sort(rng.uniform(0.0, 2.0 * np.pi, k0))
        if np.min(np.diff(np.r_[th, th[0] + 2.0 * np.pi])) < 0.15:
            continue
        r = np.ones(k0) if convex else rng.uniform(0.35, 1.0, k0)
        P = np.c_[r * np.cos(th), r * np.sin(th) * rng.uniform(0.4, 1.0)]
        if convex:
            P = np.asarray(shapely.convex_hull(shapely.multipoints(P)).exterior.coords)[:-1]
        pts = [np.asarray(p, float) for p in P]
        if rng.random() < 0.6:  # a short edge: cut a corner
            i = int(rng.integers(len(pts)))
            v, a, b = pts[i], pts[i - 1], pts[(i + 1) % len(pts)]
            s1, s2 = rng.uniform(0.02, 0.06, 2)
            pts[i:i + 1] = [v + s1 * (a - v), v + s2 * (b - v)]
        for _s in range(int(rng.integers(1, 4))):  # nearly straight corners: 1-10 deg of turning
            i = int(rng.integers(len(pts)))
            a, b = pts[i], pts[(i + 1) % len(pts)]
            d = b - a
            Ld = float(np.linalg.norm(d))
            t = rng.uniform(0.3, 0.7)
            h = np.tan(np.radians(rng.uniform(1.0, 10.0))) / (1.0 / (t * Ld) + 1.0 / ((1.0 - t) * Ld))
            out = np.array([d[1], -d[0]]) / Ld
            if not shapely.Polygon(np.array(pts)).exterior.is_ccw:
                out = -out
            pts.insert(i + 1, a + t * d + (1.0 if convex or rng.random() < 0.5 else -1.0) * h * out)
        P = np.array(pts)
        if not 4 <= len(P) <= n_max:
            continue
        poly = shapely.Polygon(P)
        if not poly.is_valid or poly.area <= 0:
            continue
        if not poly.exterior.is_ccw:
            P = P[::-1]
        P = (P - P.mean(axis=0)) / np.ptp(P, axis=0).max() * rng.uniform(*span)
        turn = _turning_deg(P)
        if np.any(np.abs(turn) > 160.0):  # no spike sharper than 20 deg
            continue
        n = len(P)
        sel = rng.random(n) < 0.6
        sel[np.argmin(np.abs(turn))] = True
        if sel.sum() < 3:
            sel[rng.choice(n, 3, replace=False)] = True
        idx = np.flatnonzero(sel)
        A = np.zeros((3, 2 * len(idx)))
        A[0, 0::2] = A[1, 1::2] = 1.0
        rr = P[idx] - P.mean(axis=0)
        A[2, 0::2], A[2, 1::2] = -rr[:, 1], rr[:, 0]
        x = rng.normal(size=2 * len(idx))
        x -= A.T @ np.linalg.solve(A @ A.T, A @ x)  # zero net force and moment
        if np.linalg.norm(x) < 1e-3:
            continue
        f = np.zeros((n, 2))
        f[idx] = x.reshape(-1, 2) / np.abs(x).max() * rng.uniform(1e3, 1e5)
        return P, f, {"convex": convex, "turning_deg": turn}
    raise RuntimeError(f"no case for seed {seed}")
