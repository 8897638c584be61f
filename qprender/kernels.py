"""Compiled kernels: the guard's per-row loop in numba's nopython mode.

A handful of rows is checked several times every control step; written in Python the loop
costs more in calls than in arithmetic (4.6 µs a call against 0.35 µs compiled, measured in
docs/benchmarks.md). The kernel is compiled with ``cache=True`` and called once when this
module is imported, on the array types the renderer passes (C-ordered float64); the module
is imported when a :class:`~qprender.Renderer` is made (:func:`qprender.guard.load_kernels`),
so the compilation, or the load from numba's cache, never falls inside a control period.
``tests/test_guard.py`` keeps the clear numpy expression as the oracle.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from .state import FloatArray


@numba.njit(cache=True, nogil=True)
def _max_row_violation(C: Any, z: Any, Cz: Any, lower: Any, upper: Any, atol: float,
                       rtol: float, cap: float) -> float:
    if C.shape[0] == 0:
        return -math.inf
    z_inf = 0.0
    for v in z:
        if not math.isfinite(v):
            return math.nan
        z_inf = max(z_inf, abs(v))
    worst = -math.inf
    for i in range(C.shape[0]):
        cz = Cz[i]
        norm = 0.0
        for j in range(C.shape[1]):
            norm += abs(C[i, j])
        if not math.isfinite(cz):
            return math.nan
        lo, up = lower[i], upper[i]
        bound = max(abs(up) if math.isfinite(up) else 0.0, abs(lo) if math.isfinite(lo) else 0.0)
        tol = min(atol + rtol * max(bound, norm * z_inf), cap)
        over, under = (cz - up) / tol, (lo - cz) / tol
        if over != over or under != under:  # a NaN bound: no row passes
            return math.nan
        worst = max(worst, over, under)
    return worst


def max_row_violation(C: FloatArray, z: FloatArray, lower: FloatArray, upper: FloatArray,
                      atol: float, rtol: float, cap: float) -> float:
    """max_i of the violation of lower_i ≤ c_i z ≤ upper_i over the row's tolerance
    ``min(atol + rtol · max(|bound_i|, ‖c_i‖₁ ‖z‖∞), cap)`` (see
    :func:`qprender.guard.max_row_violation`, which states the tolerances).

    The products C z are numpy's (BLAS's summation order, as in the oracle): a loop of
    its own would differ in round-off, which a cancelling residual c_i z − b_i magnifies.
    """
    return float(_max_row_violation(C, z, C @ z, lower, upper, atol, rtol, cap))


def _warm_up() -> None:
    """Compile (or load from the cache) for the types the renderer passes."""
    for rows in (np.zeros((0, 1)), np.ones((1, 1))):
        max_row_violation(rows, np.ones(1), np.zeros(rows.shape[0]), np.ones(rows.shape[0]),
                          1e-9, 1e-7, 1e-6)


_warm_up()
