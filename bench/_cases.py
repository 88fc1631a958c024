"""Shared load cases of the 2D benchmarks (random polygons with self-equilibrated loads, Michell cases)."""
from __future__ import annotations

import numpy as np


def equilibrate(P: np.ndarray, Fo: np.ndarray, loaded=None) -> np.ndarray:
    """Project vertex forces onto the self-equilibrated subspace (zero net force and moment), changing
    only the ``loaded`` vertices (default: all)."""
    n = len(P)
    loaded = np.ones(n, bool) if loaded is None else np.asarray(loaded, bool)
    r = P - P.mean(axis=0)
    # constraints C f = 0: sum fx, sum fy, sum (x fy - y fx)
    C = np.zeros((3, 2 * n))
    C[0, 0::2] = 1
    C[1, 1::2] = 1
    C[2, 0::2] = -r[:, 1]
    C[2, 1::2] = r[:, 0]
    keep = np.repeat(loaded, 2)
    C = C * keep
    f = Fo.ravel() * keep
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
    loaded = np.ones(n_poly, bool)
    if n_loaded is not None and n_loaded < n_poly:
        loaded[rng.choice(n_poly, n_poly - n_loaded, replace=False)] = False
    Fo = equilibrate(P, Fo, loaded)
    Fo /= np.abs(Fo).max()
    return P, Fo


def michell_cases():
    """The load cases of bench/michell2d.py: name -> (polygon, forces, known optimum or None)."""
    cases = {}
    # unit square, pure shear tau = 1 lumped at the corners: a diagonal tie + a diagonal strut, Σ|f|ℓ = 2
    cases["square_shear"] = ([[0, 0], [1, 0], [1, 1], [0, 1]],
                             [[-0.5, -0.5], [-0.5, 0.5], [0.5, 0.5], [0.5, -0.5]], 2.0)
    # three-point bending: 4 x 1 beam, F = 1 down at the bottom middle, 1/2 up at the bottom corners
    cases["three_point"] = ([[0, 0], [2, 0], [4, 0], [4, 1], [0, 1]],
                            [[0, 0.5], [0, -1], [0, 0.5], [0, 0], [0, 0]], None)
    # L-shaped domain: the two tips pulled by a couple, balanced at the outer corner
    P = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    f0 = np.zeros((6, 2))
    f0[2] = [0, -1]
    f0[4] = [-1, 0]
    f0[0] = [1, 1]
    cases["L_shape"] = (P.tolist(), equilibrate(P, f0, [True, False, True, False, True, False]).tolist(), None)
    P, f = random_case(11, n_poly=7, n_loaded=4)
    cases["irregular"] = (P.tolist(), f.tolist(), None)
    P, f = random_case(5, n_poly=9)
    cases["random"] = (P.tolist(), f.tolist(), None)
    return cases
