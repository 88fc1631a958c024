"""Planarize: planar quad panels in equilibrium (Kilian et al. 2017 § 3.3 step 3; Tang et al. 2014).

* :func:`planarize` — the pure function (arrays in, arrays out; settings :class:`PlanarizeOptions`), see
  :mod:`nodes.planarize.core`;
* :class:`Planarize` — the node (PolyMesh + Boundary (+ StressField) -> Structure);
* :mod:`nodes.planarize.families` — the constraint families; :mod:`nodes.planarize_check` — the
  independent verification (planarity, loads, equilibrium residuals, Hausdorff distance).
"""
from .core import (
                   DEFAULT_WEIGHTS,
                   PlanarizeError,
                   PlanarizeOptions,
                   corner_vertices,
                   equilibrium_matrix,
                   exact_force_densities,
                   least_distance_projection,
                   planarize,
)
from .node import Planarize
from .weld import weld_collapsed_members

__all__ = [
                   "DEFAULT_WEIGHTS",
                   "Planarize",
                   "PlanarizeError",
                   "PlanarizeOptions",
                   "corner_vertices",
                   "equilibrium_matrix",
                   "exact_force_densities",
                   "least_distance_projection",
                   "planarize",
                   "weld_collapsed_members",
]
