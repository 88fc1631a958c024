"""Seeded random boundaries for robustness tests and benches (issue 17): shells and 2D trusses.

Every case is a plain dict, ready to be put into a graph's ``BoundaryInput`` node::

    {"name": "shell_007_nonconvex_n8", "family": "shell", "seed": 17, "index": 7,
     "boundary": {"polygon": [[x, y], ...], "z": [...], "support": [...], "target_vertices": 1100},
     "features": {...}}                      # what was drawn: convex, span_m, straight corners, short edge, ...

(2D trusses: ``"boundary": {"polygon", "forces", "target_vertices"}``). Case ``index`` of a seed is drawn
from its own generator ``numpy.random.default_rng([seed, family, index])``, so the first k cases do not
depend on how many are asked for, and the same (seed, index) always gives the same case.

Polygons (both families):

* vertex count 4-9 for shells, 4-16 for 2D trusses, counter-clockwise (BoundaryInput's orientation; it
  would reorient a clockwise polygon), simple (shapely: valid, no self-intersection, no repeated vertex);
* convex (vertices on an ellipse of random aspect) or non-convex (an L, or star-shaped with random radii
  and one or two dented vertices: at least one reflex corner), every interior angle in
  [MIN_ANGLE_DEG, 360 - MIN_ANGLE_DEG];
* "span" = the largest distance between two vertices, drawn uniformly in [10, 60] m;
* features drawn per case: a nearly straight corner (a vertex inserted on an edge and pushed outwards so
  that its interior angle is a drawn value in [170, 179] deg), a short edge (a corner cut by an edge of
  0.5-3 % of the span).

Shells: one support kind per edge ("fixed", "free_z", "none": nodes/records.py SUPPORT_KINDS), at least one
supported edge (fixed or free_z), and heights per vertex: flat, a sloped plane (grade up to 15 %), or a
sloped plane plus random vertex offsets (up to 3 % of the span).

2D trusses: forces [fx, fy] (N) on a random subset of at least two vertices, projected onto the
self-equilibrated subspace (net force and net moment zero: the least-squares projection, exact to
rounding, checked to 1e-12 relative), scaled so the largest is 10-100 kN.

The graph builders :func:`shell_graph` / :func:`truss_graph` put a case into a template graph (e.g.
graphs/demo.json, graphs/truss2d_square_shear.json) with the BoundaryInput params replaced.
"""
from __future__ import annotations

import copy
import math

import numpy as np

from nodes.boundary import signed_area

__all__ = ["MIN_ANGLE_DEG", "SPAN_RANGE_M", "STRAIGHT_RANGE_DEG", "SUPPORT_CHOICES", "corner_angles_deg",
           "equilibrium_error", "is_simple", "polygon_span", "random_polygon", "self_equilibrated_loads",
           "shell_case", "shell_cases", "shell_graph", "signed_area", "truss_case", "truss_cases", "truss_graph"]

SPAN_RANGE_M = (10.0, 60.0)           #: span (largest vertex distance) range, m
STRAIGHT_RANGE_DEG = (170.0, 179.0)   #: interior angle of a nearly straight corner, deg
SHORT_EDGE_RANGE = (0.005, 0.03)      #: short edge length / span
MIN_ANGLE_DEG = 25.0                  #: every interior angle lies in [MIN_ANGLE_DEG, 360 - MIN_ANGLE_DEG]
SUPPORT_CHOICES = ("fixed", "free_z", "none")
SHELL_VERTICES = (4, 9)
TRUSS_VERTICES = (4, 16)
_FAMILY = {"shell": 1, "truss2d": 2}


def corner_angles_deg(P) -> np.ndarray:
    """Interior angle at every vertex of a counter-clockwise polygon (deg, in (0, 360))."""
    P = np.asarray(P, dtype=np.float64)
    a = np.roll(P, 1, axis=0) - P   # to the previous vertex
    b = np.roll(P, -1, axis=0) - P  # to the next vertex
    # ccw polygon: the interior lies to the left of the edges; the angle from b to a, counter-clockwise
    ang = np.arctan2(b[:, 0] * a[:, 1] - b[:, 1] * a[:, 0], np.sum(a * b, axis=1))
    return np.degrees(np.mod(ang, 2 * np.pi))


def polygon_span(P) -> float:
    """Largest distance between two vertices (m)."""
    P = np.asarray(P, dtype=np.float64)
    d = P[:, None, :] - P[None, :, :]
    return float(np.sqrt(np.einsum("ijk,ijk->ij", d, d).max()))


def is_simple(P) -> bool:
    """shapely: a valid polygon whose ring is simple (no self-intersection) and has no repeated vertex."""
    import shapely

    P = np.asarray(P, dtype=np.float64)
    if len(P) < 3 or len(np.unique(P, axis=0)) != len(P):
        return False
    poly = shapely.Polygon(P)
    return bool(poly.is_valid and poly.exterior.is_simple and poly.area > 0)


def _scale_to_span(P, span, rng):
    P = P - P.mean(axis=0)
    P = P * (span / polygon_span(P))
    return P + rng.uniform(-50.0, 50.0, 2)  # an arbitrary origin, as a user's site coordinates


def _straight_corner(P, k, angle_deg):
    """Insert a vertex at the midpoint of edge k (P[k] -> P[k+1]), pushed outwards so that its
    interior angle is angle_deg (< 180). For offset d at the midpoint of an edge of length L the interior
    angle is 180 - 2 atan(2 d / L) deg, so d = L/2 tan((180 - angle)/2)."""
    a, b = P[k], P[(k + 1) % len(P)]
    t = b - a
    L = float(np.linalg.norm(t))
    out = np.array([t[1], -t[0]]) / L  # right of the edge = outside of a ccw polygon
    d = 0.5 * L * math.tan(math.radians(180.0 - angle_deg) / 2)
    m = 0.5 * (a + b) + d * out
    return np.insert(P, k + 1, m, axis=0)


def _short_edge(P, k, length):
    """Cut corner k by a short edge of the given length: P[k] becomes two vertices on its two edges, at
    equal distance r from it, r chosen so that the cut is ``length`` long."""
    n = len(P)
    u = P[(k - 1) % n] - P[k]
    v = P[(k + 1) % n] - P[k]
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    r = length / float(np.linalg.norm(u - v))
    return np.concatenate([P[:k], [P[k] + r * u, P[k] + r * v], P[k + 1:]])


def _dent(P, k, t):
    """Move vertex k inwards past the chord of its neighbours: to m + t (c - m), m the chord's midpoint,
    c the vertex centroid (a reflex corner; the vertex stays in the triangle of the chord and c)."""
    n = len(P)
    m = 0.5 * (P[(k - 1) % n] + P[(k + 1) % n])
    P = P.copy()
    P[k] = m + t * (P.mean(axis=0) - m)
    return P


def _l_shape(rng):
    """An L-shaped hexagon (counter-clockwise) with random arm widths, rotated at random."""
    a, b = 1.0, rng.uniform(0.5, 1.0)
    u, v = rng.uniform(0.3, 0.7) * a, rng.uniform(0.3, 0.7) * b
    P = np.array([[0, 0], [a, 0], [a, v], [u, v], [u, b], [0, b]], dtype=np.float64)
    c, s = math.cos(th := rng.uniform(0, 2 * np.pi)), math.sin(th)
    return P @ np.array([[c, s], [-s, c]])


def random_polygon(rng: np.random.Generator, n: int, *, convex: bool, span_m: float,
                   n_straight: int = 0, short_edge: bool = False, max_tries: int = 200) -> tuple[np.ndarray, dict]:
    """A simple counter-clockwise polygon with exactly ``n`` vertices (m) and its drawn features.

    The base polygon has n - n_straight - short_edge vertices: on an ellipse (convex), or non-convex: an L
    (six base vertices, half the time) or star-shaped with radii in [0.6, 1] and one or two vertices dented
    inwards past the chord of their neighbours (a reflex corner); then ``n_straight`` nearly straight corners
    are inserted and one corner is cut by a short edge. Drawn again until simple with every angle in range.
    """
    n_base = n - n_straight - int(short_edge)
    if n_base < 3 + (0 if convex else 1):
        raise ValueError(f"n={n} too small for {n_straight} straight corners and short_edge={short_edge}")
    for _ in range(max_tries):
        jit = rng.uniform(-0.3, 0.3, n_base) * 2 * np.pi / n_base
        th = np.linspace(0.0, 2 * np.pi, n_base, endpoint=False) + jit + rng.uniform(0, 2 * np.pi)
        if convex:
            aspect = rng.uniform(0.4, 1.0)
            P = np.c_[np.cos(th), aspect * np.sin(th)]
        elif n_base == 6 and rng.random() < 0.5:
            P = _l_shape(rng)
        else:
            rad = rng.uniform(0.6, 1.0, n_base)
            P = np.c_[rad * np.cos(th), rad * np.sin(th)]
            dents = rng.choice(n_base, 1 + int(n_base >= 7 and rng.random() < 0.5), replace=False)
            for k in dents:
                P = _dent(P, int(k), float(rng.uniform(0.15, 0.6)))
        P = _scale_to_span(P, span_m, rng)
        if signed_area(P) <= 0 or not is_simple(P):
            continue
        ang = corner_angles_deg(P)
        reflex = np.sum(ang > 180.0)
        if (convex and reflex) or (not convex and not reflex):
            continue
        inserted = np.zeros(len(P), bool)
        for _s in range(n_straight):
            # not on an edge at an inserted corner (that would change its angle); a longer edge is more likely
            elen = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1) * ~(inserted | np.roll(inserted, -1))
            k = int(rng.choice(len(P), p=elen / elen.sum()))
            P = _straight_corner(P, k, float(rng.uniform(*STRAIGHT_RANGE_DEG)))
            inserted = np.insert(inserted, k + 1, True)
        short = None
        if short_edge:
            ang = corner_angles_deg(P)
            cand = np.flatnonzero(ang < 160.0)  # cut a real corner
            if not cand.size:
                continue
            k = int(rng.choice(cand))
            short = float(rng.uniform(*SHORT_EDGE_RANGE)) * span_m
            P = _short_edge(P, k, short)
            inserted = np.insert(inserted, k + 1, False)
        if len(P) != n or signed_area(P) <= 0 or not is_simple(P):
            continue
        ang = corner_angles_deg(P)
        if ang.min() < MIN_ANGLE_DEG or ang.max() > 360.0 - MIN_ANGLE_DEG:
            continue
        straight = [float(a) for a in ang[inserted]]
        if any(not STRAIGHT_RANGE_DEG[0] <= a <= STRAIGHT_RANGE_DEG[1] for a in straight):
            continue  # pragma: no cover - the inserted corners keep their drawn angle
        elen = np.linalg.norm(np.roll(P, -1, axis=0) - P, axis=1)
        if short is None and elen.min() < SHORT_EDGE_RANGE[1] * span_m:
            continue  # an unintended short edge
        return P, {"convex": bool(ang.max() < 180.0), "n_vertices": int(n), "span_m": polygon_span(P),
                   "straight_corner_deg": straight, "short_edge_m": short,
                   "min_angle_deg": float(ang.min()), "max_angle_deg": float(ang.max()),
                   "min_edge_m": float(elen.min())}
    raise RuntimeError(f"no valid polygon after {max_tries} tries (n={n}, convex={convex})")


def _draw_polygon(rng, n_range):
    convex = bool(rng.random() < 0.5)
    n = int(rng.integers(n_range[0], n_range[1] + 1))
    extra_max = n - 3 - (0 if convex else 1)
    n_straight = int(min(rng.choice([0, 1, 1, 2]), extra_max))
    short_edge = bool(rng.random() < 0.4 and n - n_straight - 1 >= 3 + (0 if convex else 1))
    span = float(rng.uniform(*SPAN_RANGE_M))
    return random_polygon(rng, n, convex=convex, span_m=span, n_straight=n_straight, short_edge=short_edge)


def _rng(seed: int, family: str, index: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), _FAMILY[family], int(index)])


def shell_case(seed: int, index: int, target_vertices: int = 1100) -> dict:
    """Shell case ``index`` of ``seed``: polygon, per-vertex heights z (m), per-edge support kinds."""
    rng = _rng(seed, "shell", index)
    P, feat = _draw_polygon(rng, SHELL_VERTICES)
    n = len(P)
    mix = rng.choice(["all_fixed", "mixed", "mixed", "mixed"])
    if mix == "all_fixed":
        support = ["fixed"] * n
    else:
        support = [str(s) for s in rng.choice(SUPPORT_CHOICES, size=n, p=[0.5, 0.25, 0.25])]
        if not any(s != "none" for s in support):
            support[int(rng.integers(n))] = str(rng.choice(["fixed", "free_z"]))
    heights = str(rng.choice(["flat", "sloped", "sloped_noisy"]))
    span = feat["span_m"]
    z = np.zeros(n)
    if heights != "flat":
        grade = rng.uniform(0.02, 0.15)
        direction = rng.uniform(0, 2 * np.pi)
        z = grade * ((P - P.mean(axis=0)) @ np.array([math.cos(direction), math.sin(direction)]))
        if heights == "sloped_noisy":
            z = z + rng.uniform(-0.03, 0.03, n) * span
        z = z + rng.uniform(-2.0, 5.0)
    feat.update({"support_mix": str(mix), "heights": heights})
    kind = "convex" if feat["convex"] else "nonconvex"
    return {"name": f"shell_{index:03d}_{kind}_n{n}", "family": "shell", "seed": int(seed), "index": int(index),
            "boundary": {"polygon": P.tolist(), "z": z.tolist(), "support": support,
                         "target_vertices": int(target_vertices)},
            "features": feat}


def self_equilibrated_loads(P, F) -> np.ndarray:
    """The nearest (least squares) forces to F (n, 2) with zero net force and zero net moment about the
    vertex centroid: F - C^T (C C^T)^-1 C F for the 3 x 2n equilibrium operator C; vertices with F = 0
    stay unloaded (C restricted to the loaded ones)."""
    P = np.asarray(P, dtype=np.float64)
    F = np.asarray(F, dtype=np.float64)
    loaded = np.repeat(np.linalg.norm(F, axis=1) > 0, 2)
    r = P - P.mean(axis=0)
    n = len(P)
    C = np.zeros((3, 2 * n))
    C[0, 0::2] = 1.0
    C[1, 1::2] = 1.0
    C[2, 0::2] = -r[:, 1]
    C[2, 1::2] = r[:, 0]
    C = C[:, loaded]
    f = F.ravel()[loaded]
    for _ in range(2):  # a second pass removes the rounding of the first
        f = f - C.T @ np.linalg.solve(C @ C.T, C @ f)
    out = np.zeros(2 * n)
    out[loaded] = f
    return out.reshape(n, 2)


def equilibrium_error(P, F) -> tuple[float, float]:
    """(|net force| / sum |f_i|, |net moment about the vertex centroid| / (sum |f_i| * span)): both 0 for
    self-equilibrated loads."""
    P = np.asarray(P, dtype=np.float64)
    F = np.asarray(F, dtype=np.float64)
    total = float(np.linalg.norm(F, axis=1).sum())
    r = P - P.mean(axis=0)
    net = np.linalg.norm(F.sum(axis=0))
    mom = abs(float(np.sum(r[:, 0] * F[:, 1] - r[:, 1] * F[:, 0])))
    return float(net / total), float(mom / (total * polygon_span(P)))


def truss_case(seed: int, index: int, target_vertices: int = 3000) -> dict:
    """2D truss case ``index`` of ``seed``: polygon and self-equilibrated vertex forces (N)."""
    rng = _rng(seed, "truss2d", index)
    P, feat = _draw_polygon(rng, TRUSS_VERTICES)
    n = len(P)
    for _ in range(100):
        k = int(rng.integers(2, n + 1))
        loaded = np.zeros(n, bool)
        loaded[rng.choice(n, k, replace=False)] = True
        if feat["straight_corner_deg"] and rng.random() < 0.7:  # load a nearly straight corner
            ang = corner_angles_deg(P)
            loaded[int(np.argmin(np.abs(ang - 175.0)))] = True
        F = rng.normal(size=(n, 2)) * loaded[:, None]
        F = self_equilibrated_loads(P, F)
        mag = np.linalg.norm(F, axis=1)
        # a load that the projection shrank to nearly nothing is dropped (as an unloaded vertex)
        if np.sum(mag > 0.05 * mag.max()) >= 2:
            F[mag <= 0.05 * mag.max()] = 0.0
            F = self_equilibrated_loads(P, F)
            mag = np.linalg.norm(F, axis=1)
            if np.sum(mag > 0) >= 2:
                break
    else:  # pragma: no cover - a failure of the draw, not of the input
        raise RuntimeError("could not draw self-equilibrated loads")
    F = F * (float(rng.uniform(1e4, 1e5)) / mag.max())
    feat.update({"n_loaded": int(np.sum(np.linalg.norm(F, axis=1) > 0)),
                 "loaded_angles_deg": corner_angles_deg(P)[np.linalg.norm(F, axis=1) > 0].tolist()})
    kind = "convex" if feat["convex"] else "nonconvex"
    return {"name": f"truss_{index:03d}_{kind}_n{n}", "family": "truss2d", "seed": int(seed), "index": int(index),
            "boundary": {"polygon": P.tolist(), "forces": F.tolist(), "target_vertices": int(target_vertices)},
            "features": feat}


def shell_cases(n: int, seed: int) -> list[dict]:
    """The first n shell cases of ``seed``."""
    return [shell_case(seed, i) for i in range(n)]


def truss_cases(n: int, seed: int) -> list[dict]:
    """The first n 2D truss cases of ``seed``."""
    return [truss_case(seed, i) for i in range(n)]


def _with_boundary(template: dict, case: dict, node: str, keep: tuple[str, ...]) -> dict:
    g = copy.deepcopy(template)
    if node not in g.get("nodes", {}) or g["nodes"][node].get("type") != "BoundaryInput":
        raise ValueError(f"template has no BoundaryInput node {node!r}")
    old = g["nodes"][node].get("params", {})
    params = {k: old[k] for k in keep if k in old}
    params.update(copy.deepcopy(case["boundary"]))
    g["nodes"][node]["params"] = params
    g["name"] = case["name"]
    return g


def shell_graph(template: dict, case: dict, node: str = "boundary") -> dict:
    """The template graph (e.g. graphs/demo.json) with its BoundaryInput params replaced by the case's
    (min_angle_deg kept if the template sets it)."""
    return _with_boundary(template, case, node, ("min_angle_deg",))


def truss_graph(template: dict, case: dict, node: str = "boundary", cells_across: int = 20) -> dict:
    """The template 2D graph (e.g. graphs/truss2d_square_shear.json) with its BoundaryInput params replaced;
    QuadExtract's edge_length (every QuadExtract node) is set to the planform's bounding-box size /
    ``cells_across``, as the example graphs do (20 cells across)."""
    g = _with_boundary(template, case, node, ("min_angle_deg", "creases"))
    P = np.asarray(case["boundary"]["polygon"], dtype=np.float64)
    h = float(np.ptp(P, axis=0).max()) / cells_across
    for spec in g["nodes"].values():
        if spec.get("type") == "QuadExtract":
            spec.setdefault("params", {})["edge_length"] = h
    return g
