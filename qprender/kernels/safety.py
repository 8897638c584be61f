"""Compiled kernel of the safety filter's armed path, over rows of set-points.

[`SafetyFilter`][qprender.control.SafetyFilter] calls it with its own row, the study's batch
engine with its B trials (`SafetyFilter.armed_rows`). In a module of its own so that the
device loop compiles (or loads from numba's cache) this kernel alone, never the batch's.
"""

from __future__ import annotations

import math
from typing import Any

import numba
from numba import types

#: The flag a non-finite set-point sets in its row.
FLAG_NON_FINITE = 8

_F = types.float64
_R2 = types.Array(types.float64, 2, "A", readonly=True)
_B2 = types.Array(types.float64, 2, "A")
_I1 = types.Array(types.int64, 1, "A")


@numba.njit((_R2, _B2, _F, _F, _F, _B2, _I1), cache=True, nogil=True)
def safety_rows(desired: Any, last: Any, ramp: float, max_force: float, step: float,
                out: Any, flags: Any) -> None:
    """The safety filter's armed path of every state: the set-point clipped to
    ±max_force, times the engage ramp, at most ``step`` from the last one, clipped again
    (``last`` updated in place); a non-finite set-point sets bit `FLAG_NON_FINITE`."""
    B, m = desired.shape
    for s in range(B):
        for i in range(m):
            v = desired[s, i]
            if not math.isfinite(v):
                flags[s] |= FLAG_NON_FINITE
            target = min(max(v, -max_force), max_force) * ramp
            v = min(max(target, last[s, i] - step), last[s, i] + step)
            v = min(max(v, -max_force), max_force)
            last[s, i] = v
            out[s, i] = v


safety_rows.disable_compile()  # another argument type is an error, never a compilation
