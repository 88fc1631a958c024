"""Shared load cases of the 2D benchmarks (random polygons with self-equilibrated loads, Michell cases)."""
from __future__ import annotations

import numpy as np


def equilibrate(P: np.ndarray, Fo: np.ndarray) -> np.ndarray:
    """Project vertex forces onto the self-equilibrated subspace (zero net force and moment)."""
    n = len(P)
    r = P - P.mean(axis=0)
    # constraints C f = 0: sum fx, sum fy, sum (x fy - y fx)
    C = np.zeros((3, 2 * n))
    C[0, 0::2] = 1
    C[1, 1::2] = 1
    C[2, 0::2] = -r[:, 1]
    C[2, 1::2] = r[:, 0]
    f = Fo.ravel()
    f = f - C.T @ np.linalg.solve(C @ C.T, C @ f)
    return f.reshape(n, 2)


def random_case(seed: int, n_poly: int = 8, n_loaded: int | None = None):
    """A random star-shaped polygon (radius 0.6-1 m) with random self-equilibrated vertex loads (N)."""
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n_poly))
    # keep angles apart so the polygon is well shaped
    ang = np.linspace(0, 2 * np.pi, n_poly, endpoint=False) + rng.uniform(-0.25, 0.25, n_poly) * 2 * np.pi / n_poly
    rad = rng.uniform(0.6, 1.0, n_poly)
    P = np.c_[rad * np.cos(ang), rad * np.sin(ang)]
    Fo = rng.normal(size=(n_poly, 2))
    if n_loaded is not None and n_loaded < n_poly:
        Fo[rng.choice(n_poly, n_poly - n_loaded, replace=False)] = 0.0
    Fo = equilibrate(P, Fo)
    Fo /= np.abs(Fo).max()
    return P, Fo
