"""QP solver backends, one file each, and the registry that names them."""

from .base import Backend, SolverResult
from .registry import CLOSED_FORM, GENERIC_PREFIX, available_solvers, loop_solvers, make_backend

__all__ = [
    "CLOSED_FORM",
    "GENERIC_PREFIX",
    "Backend",
    "SolverResult",
    "available_solvers",
    "loop_solvers",
    "make_backend",
]
