"""Compiled kernel of the recursive least-squares estimate of K_st, over rows of estimators.

[`rls_rows()`][qprender.kernels.estimators.rls_rows] is one update of every row of
[`RecursiveLeastSquares`][qprender.stiffness.RecursiveLeastSquares]'s state (the
estimate θ and its covariance P, the pose's mean and covariance, the last pose taken): a
lone estimator is a row, the batch engine's estimators are rows of one state and one call.
What follows an update (regularising an excited estimate) stays with the estimator.

Compiled eagerly with ``cache=True`` when this module is imported (an estimator imports it
when it is made).
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np
from numba import types

#: Row statuses: the sample was not finite (held), moved less than min_dx (skipped), or was
#: taken (the caller then compares the excitation with its threshold).
NOT_FINITE, SKIPPED, TAKEN = range(3)
#: Bits of a row's flags: it has a last pose, a pose mean.
HAS_LAST, HAS_MEAN = 1, 2

_R2 = types.Array(types.float64, 2, "A", readonly=True)
_R1 = types.Array(types.float64, 1, "A", readonly=True)
_B1 = types.Array(types.float64, 1, "A")
_B2 = types.Array(types.float64, 2, "A")
_B3 = types.Array(types.float64, 3, "A")
_I1 = types.Array(types.int64, 1, "A")


@numba.njit((_R2, _R2, _R1, _R1, _R1, _B3, _B3, _B2, _B3, _B2, _I1, _B1, _B1, _I1, _B2),
            cache=True, nogil=True)
def rls_rows(x: Any, gamma: Any, forgetting: Any, window: Any, min_dx: Any, theta: Any,
             P: Any, mean: Any, cov: Any, last: Any, flags: Any, excitation: Any,
             peak: Any, status: Any, scratch: Any) -> None:
    """One sample (x, γ) (B, n) into each row's estimate: skipped when not finite or when
    no joint moved by ``min_dx`` since the last sample taken; otherwise the pose's
    exponentially weighted mean and covariance (memory ``window``) and the RLS step on
    γ = K x + b with forgetting λ (θ (B, n + 1, n): K's columns then b; P (B, n + 1,
    n + 1), symmetrised), the excitation (the covariance's smallest eigenvalue) and its
    peak. ``status`` (B,): `NOT_FINITE`, `SKIPPED` or `TAKEN`. ``scratch``
    (2, n + 1)."""
    B, n = x.shape
    phi, Pphi = scratch[0], scratch[1]
    for b in range(B):
        finite = True
        for i in range(n):
            finite = finite and np.isfinite(x[b, i]) and np.isfinite(gamma[b, i])
        if not finite:
            status[b] = NOT_FINITE
            continue
        if flags[b] & HAS_LAST:
            moved = 0.0
            for i in range(n):
                moved = max(moved, abs(x[b, i] - last[b, i]))
            if moved < min_dx[b]:
                status[b] = SKIPPED
                continue
        for i in range(n):
            last[b, i] = x[b, i]
        flags[b] |= HAS_LAST
        w = window[b]
        if not flags[b] & HAS_MEAN:
            for i in range(n):
                mean[b, i] = x[b, i]
            flags[b] |= HAS_MEAN
        for i in range(n):
            mean[b, i] = w * mean[b, i] + (1 - w) * x[b, i]
        for i in range(n):
            for j in range(n):
                cov[b, i, j] = w * cov[b, i, j] + (1 - w) * (
                    (x[b, i] - mean[b, i]) * (x[b, j] - mean[b, j]))
        for i in range(n):
            phi[i] = x[b, i]
        phi[n] = 1.0
        denominator = 0.0
        for i in range(n + 1):
            s = 0.0
            for j in range(n + 1):
                s += P[b, i, j] * phi[j]
            Pphi[i] = s
            denominator += phi[i] * s
        denominator += forgetting[b]
        for j in range(n):
            predicted = 0.0
            for i in range(n + 1):
                predicted += phi[i] * theta[b, i, j]
            residual = gamma[b, j] - predicted
            for i in range(n + 1):
                theta[b, i, j] += Pphi[i] / denominator * residual
        lam = forgetting[b]
        for i in range(n + 1):
            for j in range(n + 1):
                P[b, i, j] = (P[b, i, j] - Pphi[i] / denominator * Pphi[j]) / lam
        for i in range(n + 1):
            for j in range(i + 1, n + 1):
                v = 0.5 * (P[b, i, j] + P[b, j, i])
                P[b, i, j] = v
                P[b, j, i] = v
        e = np.linalg.eigvalsh(cov[b].copy())[0]
        excitation[b] = e
        peak[b] = max(peak[b], e)
        status[b] = TAKEN


rls_rows.disable_compile()  # another argument type is an error, never a compilation
