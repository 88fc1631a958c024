"""Guided projection solver (Tang et al. 2014) and its sparse SPD backends."""
from .gp import (
           Constraint,
           Energy,
           GPResult,
           NormalEquations,
           Variables,
           check_jacobian,
           coo_jacobian,
           solve,
)
from .linalg import BACKENDS, Backend, make_backend

__all__ = [
           "BACKENDS",
           "Backend",
           "Constraint",
           "Energy",
           "GPResult",
           "NormalEquations",
           "Variables",
           "check_jacobian",
           "coo_jacobian",
           "make_backend",
           "solve",
]
