"""Compiled kernels (numba) for the small loops of every control step.

The kernels live in [`qprender.kernels.compiled`][qprender.kernels.compiled]; importing it loads
numba and compiles
them, or loads them from numba's cache. This package imports it on first use, or when
`load()` is called (a [`Renderer`][qprender.Renderer] calls it when it is made), so that
``import qprender`` does not load numba and no control period pays the compilation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the names' types, for mypy; at run time they bind on first use
    from .compiled import (
        all_finite,
        clip,
        intervals,
        kkt_error,
        kkt_solution,
        lstsq_one_column,
        lu_solve_transposed,
        max_row_violation,
        normalize_rows,
        reduction,
    )

__all__ = ["all_finite", "clip", "intervals", "kkt_error", "kkt_solution", "load",
           "lstsq_one_column",
           "lu_solve_transposed", "max_row_violation", "normalize_rows", "reduction"]


_KERNELS = tuple(name for name in __all__ if name != "load")


def load() -> None:
    """Compile the kernels (or load them from numba's cache) and bind them here."""
    from . import compiled

    for name in _KERNELS:
        globals()[name] = getattr(compiled, name)


def __getattr__(name: str) -> Any:
    if name in _KERNELS:
        load()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
