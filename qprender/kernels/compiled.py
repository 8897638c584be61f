"""Compiled kernels: the small loops of every control step, in numba's nopython mode.

The guard's row check and the actuator reduction ([`qprender.projection`][qprender.projection])
work on a
handful of rows and actuators; written in numpy or Python they cost more in calls than in
arithmetic (the row check: 4.6 µs a call against 1.3 µs compiled; docs/benchmarks.md has
the rest). Each kernel is compiled eagerly, with ``cache=True``, when this module is
imported, for float64 arrays of any layout; the module is imported when a
[`Renderer`][qprender.Renderer] is made (`qprender.kernels.load()`), so the compilation
(about 5 s, once per installation) or the load from numba's cache (about 0.3 s) never
falls inside a control period. The tests keep the clear numpy expression of each as its
oracle (``tests/test_guard.py``, ``tests/test_projection.py``).

Two-argument ``max``/``min`` are written out as `_max()`/`_min()`, Python's own
rule (the first argument unless the second is larger/smaller), so that a NaN propagates
exactly as it did in the Python forms.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numba import types
from numpy.typing import NDArray

from ..arrays import FloatArray

# Every kernel is compiled for read-only float64 arrays of any layout: numba passes a
# writable or a C-ordered array to it without a conversion, so no other array a strategy
# hands over (a transposed view, a shared read-only constant) triggers a compilation.
_V = types.Array(types.float64, 1, "A", readonly=True)
_M = types.Array(types.float64, 2, "A", readonly=True)
_F = types.float64
_W = types.Array(types.float64, 1, "A")  # written into
_WM = types.Array(types.float64, 2, "A")


@numba.njit((_M, _V, _V, _V, _V, _F, _F, _F), cache=True, nogil=True)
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
    [`qprender.guard.max_row_violation()`][qprender.guard.max_row_violation], which states the
    tolerances).

    The products C z are numpy's (BLAS's summation order, as in the oracle): a loop of
    its own would differ in round-off, which a cancelling residual c_i z − b_i magnifies.
    """
    return float(_max_row_violation(C, z, C @ z, lower, upper, atol, rtol, cap))


@numba.njit((_V,), cache=True, nogil=True)
def _all_finite(v: Any) -> bool:
    for x in v:  # noqa: SIM110 (a loop numba compiles; no generator)
        if not math.isfinite(x):
            return False
    return True


def all_finite(v: FloatArray) -> bool:
    """Every entry of the vector v finite."""
    return bool(_all_finite(v))


@numba.njit((_V, _V), cache=True, nogil=True)
def _one_column(a: Any, b: Any) -> Any:
    x = np.full(1, math.nan)
    scale = 0.0
    for i in range(a.shape[0]):
        if not (math.isfinite(a[i]) and math.isfinite(b[i])):
            return x, 0
        scale = max(scale, abs(a[i]))
    if scale == 0.0:
        x[0] = 0.0
        return x, 0
    total = 0.0  # ‖a‖ without overflow or underflow: scaled by the largest entry
    for v in a:
        total += (v / scale) * (v / scale)
    norm = scale * math.sqrt(total)
    dot = 0.0
    for i in range(a.shape[0]):
        dot += (a[i] / norm) * b[i]
    x[0] = dot / norm
    return x, 1


def lstsq_one_column(a: FloatArray, b: FloatArray) -> tuple[FloatArray, int]:
    """The least-squares x of a x ≈ b for one column a and one right-hand side b, and the
    rank: 1 unless a is zero (0); NaN and rank 0 when a or b is not finite (see
    `qprender.linalg.lstsq()`)."""
    x, rank = _one_column(a, b)
    return x, int(rank)


@numba.njit([(_M, types.Array(pivot, 1, "A", readonly=True), _V)
             for pivot in (types.int32, types.int64)], cache=True, nogil=True)
def _lu_solve_transposed(lu: Any, piv: Any, tau: Any) -> Any:
    n, m = lu.shape[0], tau.shape[0]
    x = np.zeros(n)
    x[:m] = tau
    for i in range(n):  # Uᵀ y = [τ; 0]: forward substitution
        v = x[i]
        for t in range(i):
            v -= lu[t, i] * x[t]
        x[i] = v / lu[i, i]
    for i in range(n - 1, -1, -1):  # Lᵀ w = y, L unit lower triangular
        v = x[i]
        for t in range(i + 1, n):
            v -= lu[t, i] * x[t]
        x[i] = v
    for i in range(n - 1, -1, -1):  # the row interchanges, last first
        j = piv[i]
        x[i], x[j] = x[j], x[i]
    return x


def lu_solve_transposed(lu: FloatArray, piv: NDArray[np.int32], tau: FloatArray) -> FloatArray:
    """x with Aᵀ x = [τ; 0], from LAPACK's ``getrf`` factors of A (``lu``, 0-based ``piv``
    as scipy returns it, 32- or 64-bit): what ``getrs`` with ``trans=1`` computes."""
    x: FloatArray = _lu_solve_transposed(lu, piv, tau)
    return x


@numba.njit(cache=True, nogil=True, inline="always")
def _max(a: float, b: float) -> float:
    return b if b > a else a


@numba.njit(cache=True, nogil=True, inline="always")
def _min(a: float, b: float) -> float:
    return b if b < a else a


@numba.njit((_M, _V, _WM, _W), cache=True, nogil=True)
def _normalize_rows(A: Any, b: Any, A_out: Any, b_out: Any) -> bool:
    p, d = A.shape
    norms = np.empty(p)
    scale = 0.0
    for i in range(p):
        total = 0.0
        for j in range(d):
            total += A[i, j] * A[i, j]
        norms[i] = math.sqrt(total)
        scale = _max(scale, norms[i])
    vanished = False
    for i in range(p):
        norm = norms[i]
        # a row vanished when its norm is at most 1e-300 + 1e-14 of the largest (every row
        # when the largest is 0 or NaN): it is kept as it is
        if not (scale > 0.0 and norm > 1e-300 + 1e-14 * scale):
            vanished = True
            norm = 1.0
        for j in range(d):
            A_out[i, j] = A[i, j] / norm
        b_out[i] = b[i] / norm
    return vanished


def normalize_rows(A: FloatArray, b: FloatArray, A_out: FloatArray, b_out: FloatArray) -> bool:
    """Each row of A z = b over its Euclidean norm, written into ``A_out``, ``b_out``; a row
    whose norm is at most 1e-300 + 1e-14 of the largest is copied as it is. Returns whether
    one was (see [`qprender.problem.normalized_rows()`][qprender.problem.normalized_rows])."""
    return bool(_normalize_rows(A, b, A_out, b_out))


@numba.njit(cache=True, nogil=True)
def _solve_in_place(a: Any, b: Any) -> bool:
    """a x = b by Gaussian elimination with partial pivoting (LAPACK's getrf/getrs rule),
    x written into b; False when a pivot is exactly zero (a singular a, as getrf's
    info > 0). Written out because numba's ``np.linalg.solve`` takes seconds to compile."""
    k = a.shape[0]
    for col in range(k):
        pivot, best = col, abs(a[col, col])
        for i in range(col + 1, k):
            if abs(a[i, col]) > best:
                pivot, best = i, abs(a[i, col])
        if best == 0.0:
            return False
        if pivot != col:
            for j in range(k):
                a[col, j], a[pivot, j] = a[pivot, j], a[col, j]
            for j in range(b.shape[1]):
                b[col, j], b[pivot, j] = b[pivot, j], b[col, j]
        for i in range(col + 1, k):
            f = a[i, col] / a[col, col]
            if f != 0.0:
                for j in range(col + 1, k):
                    a[i, j] -= f * a[col, j]
                for j in range(b.shape[1]):
                    b[i, j] -= f * b[col, j]
    for col in range(k - 1, -1, -1):
        for j in range(b.shape[1]):
            v = b[col, j]
            for t in range(col + 1, k):
                v -= a[col, t] * b[t, j]
            b[col, j] = v / a[col, col]
    return True


@numba.njit(cache=True, nogil=True)
def _kkt(P: Any, A: Any, M: Any, d: int, p: int, m: int, with_map: bool, K: Any) -> int:
    """[[P, Cᵀ], [C, 0]] into K's leading block, C = A, or [A; M] ``with_map``: its
    order."""
    r = p + (m if with_map else 0)
    k = d + r
    for i in range(k):
        for j in range(k):
            K[i, j] = 0.0
    for i in range(d):
        for j in range(d):
            K[i, j] = P[i, j]
    for i in range(p):
        for j in range(d):
            K[d + i, j] = A[i, j]
            K[j, d + i] = A[i, j]
    if with_map:
        for i in range(m):
            for j in range(d):
                K[d + p + i, j] = M[i, j]
                K[j, d + p + i] = M[i, j]
    return k


@numba.njit((_M, _M, _M), cache=True, nogil=True)
def _kkt_solution(P: Any, A: Any, M: Any) -> Any:
    d, p, m = P.shape[0], A.shape[0], M.shape[0]
    k = d + p + m
    kkt = np.empty((k, k))  # [[P, Cᵀ], [C, 0]], C = [A; M]
    _kkt(P, A, M, d, p, m, True, kkt)
    rhs = np.zeros((k, m))  # [0; 0; I]
    for j in range(m):
        rhs[d + p + j, j] = 1.0
    solved = _solve_in_place(kkt, rhs)
    return rhs[:d, :].copy(), solved


@numba.njit((_M, _M, _V, _M, _V, _V, _V, _M), cache=True, nogil=True)
def _reduced(P: Any, M: Any, c: Any, G: Any, lower: Any, upper: Any, z0: Any,
             W: Any) -> Any:
    d, m, r = P.shape[0], M.shape[0], G.shape[0]
    tau0 = c.copy()
    for i in range(m):
        for j in range(d):
            tau0[i] += M[i, j] * z0[j]
    exact = True  # M W = I to 1e-9 (False for NaN too)
    for i in range(m):
        for j in range(m):
            mw = 0.0
            for t in range(d):
                mw += M[i, t] * W[t, j]
            if not abs(mw - (1.0 if i == j else 0.0)) <= 1e-9:
                exact = False
    base = z0.copy()  # z0 − W τ0
    for t in range(d):
        for j in range(m):
            base[t] -= W[t, j] * tau0[j]
    R = np.zeros((r, m))
    lo = lower.copy()
    up = upper.copy()
    for i in range(r):
        offset = 0.0
        for t in range(d):
            offset += G[i, t] * base[t]
            for j in range(m):
                R[i, j] += G[i, t] * W[t, j]
        lo[i] -= offset
        up[i] -= offset
    PW = np.zeros((d, m))
    for i in range(d):
        for t in range(d):
            for j in range(m):
                PW[i, j] += P[i, t] * W[t, j]
    H = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            for t in range(d):
                H[i, j] += W[t, i] * PW[t, j]
    return tau0, H, R, lo, up, exact


def kkt_solution(P: FloatArray, A: FloatArray, M: FloatArray) -> FloatArray | None:
    """W = ∂z/∂τ of the actuator reduction: the first d rows of the solution of
    [[P, Cᵀ], [C, 0]] W' = [0; 0; I], C = [A; M]. ``None`` when that matrix is singular
    (the caller then takes the least-squares route)."""
    W, solved = _kkt_solution(P, A, M)
    return W if solved else None


def reduction(P: FloatArray, M: FloatArray, c: FloatArray, G: FloatArray, lower: FloatArray,
              upper: FloatArray, z0: FloatArray, W: FloatArray
              ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, bool]:
    """The rest of
    [`qprender.projection.reduce_to_actuators()`][qprender.projection.reduce_to_actuators] for a
    given W: τ₀ =
    M z₀ + c, WᵀPW, R = G W, the bounds less G (z₀ − W τ₀), and whether M W = I."""
    tau0, H, R, lo, up, exact = _reduced(P, M, c, G, lower, upper, z0, W)
    return tau0, H, R, lo, up, bool(exact)


@numba.njit((_M, _V, _V, _F, _F), cache=True, nogil=True)
def _intervals(R: Any, lower: Any, upper: Any, separable_rtol: float,
               interval_tol: float) -> Any:
    r, m = R.shape
    lo = np.full(m, -math.inf)
    hi = np.full(m, math.inf)
    counts = np.zeros(r, dtype=np.int64)
    consistent = True
    for i in range(r):
        peak = 0.0
        for j in range(m):
            peak = _max(peak, abs(R[i, j]))
        cut = separable_rtol * _max(peak, 1e-300)
        touched, last = 0, -1
        for j in range(m):
            if abs(R[i, j]) > cut:
                touched += 1
                last = j
        counts[i] = touched
        lb, ub = lower[i], upper[i]
        if touched == 0:  # a row on no actuator: 0 must lie within its bounds
            tol = interval_tol * _max(_max(1.0, abs(lb) if math.isfinite(lb) else 1.0),
                                      abs(ub) if math.isfinite(ub) else 1.0)
            consistent = consistent and lb <= tol and ub >= -tol
        elif touched == 1:
            a = R[i, last]
            b1, b2 = (lb / a, ub / a) if a > 0 else (ub / a, lb / a)
            lo[last] = _max(lo[last], b1)
            hi[last] = _min(hi[last], b2)
    return lo, hi, consistent, counts


def intervals(R: FloatArray, lower: FloatArray, upper: FloatArray, separable_rtol: float,
              interval_tol: float) -> tuple[FloatArray, FloatArray, bool, NDArray[np.int64]]:
    """Per-actuator [lo, hi] from the rows lower ≤ R τ ≤ upper that touch one actuator
    each, whether the rows that touch none hold at τ = 0, and how many actuators each row
    touches (coefficients above ``separable_rtol`` of the row's largest); see
    [`qprender.projection.ActuatorReduction.intervals()`][qprender.projection.ActuatorReduction.intervals]."""
    lo, hi, consistent, counts = _intervals(R, lower, upper, separable_rtol, interval_tol)
    return lo, hi, bool(consistent), counts


@numba.njit((_V, _V, _V, _F), cache=True, nogil=True)
def _clip(tau0: Any, lo: Any, hi: Any, interval_tol: float) -> Any:
    tau = np.empty_like(tau0)
    for j in range(tau0.shape[0]):
        a, b = lo[j], hi[j]
        if a > b + interval_tol * _max(1.0, abs(b)):
            return tau, False
        b = _max(a, b)
        tau[j] = _min(_max(tau0[j], a), b)  # τ₀ first: a NaN in it stays NaN
    return tau, True


def clip(tau0: FloatArray, lo: FloatArray, hi: FloatArray,
         interval_tol: float) -> FloatArray | None:
    """τ₀ clipped into [lo, hi] per actuator, an interval empty by no more than
    ``interval_tol`` relative read as the point lo; ``None`` when one is emptier."""
    tau, ok = _clip(tau0, lo, hi, interval_tol)
    return tau if ok else None


for _kernel in (_max_row_violation, _all_finite, _one_column, _lu_solve_transposed,
                _normalize_rows, _kkt_solution, _reduced, _intervals, _clip):
    _kernel.disable_compile()  # another argument type is an error, never a compilation


@numba.njit(cache=True, nogil=True)
def _fit_multipliers(C: Any, g: Any, y: Any) -> None:
    """y = argmin ‖g + Cᵀ y‖ by the normal equations (C Cᵀ + δ I) y = −C g, δ = 1e-14 of the
    largest diagonal (rows that repeat or are parallel share a multiplier instead of making
    the system singular), and one step of iterative refinement; y written in place."""
    k, d = C.shape
    if k == 0:
        return
    N = np.empty((k, k))
    biggest = 0.0
    for i in range(k):
        for j in range(k):
            v = 0.0
            for t in range(d):
                v += C[i, t] * C[j, t]
            N[i, j] = v
        biggest = _max(biggest, N[i, i])
    delta = 1e-14 * biggest if biggest > 0.0 else 1e-300
    r = g.copy()
    y[:] = 0.0
    for _ in range(2):  # the fit, then one refinement on its residual
        a = N.copy()
        for i in range(k):
            a[i, i] += delta
        b = np.empty((k, 1))
        for i in range(k):
            v = 0.0
            for t in range(d):
                v += C[i, t] * r[t]
            b[i, 0] = -v
        if not _solve_in_place(a, b):
            return
        for i in range(k):
            y[i] += b[i, 0]
        for t in range(d):
            v = g[t]
            for i in range(k):
                v += C[i, t] * y[i]
            r[t] = v


@numba.njit((_M, _V, _M, _M, _V, _V, _V, _F, _F, _F, _F, _F), cache=True, nogil=True)
def _kkt_error(P: Any, q: Any, A: Any, G: Any, lower: Any, upper: Any, z: Any,
               feas_atol: float, feas_rtol: float, feas_cap: float, kkt_atol: float,
               kkt_rtol: float) -> float:
    d, p, r = P.shape[0], A.shape[0], G.shape[0]
    g = np.empty(d)
    terms = np.empty(d)
    zmax = 0.0
    for t in range(d):
        zmax = _max(zmax, abs(z[t]))
    for i in range(d):
        v, w = q[i], abs(q[i])
        for t in range(d):
            v += P[i, t] * z[t]
            w += abs(P[i, t]) * abs(z[t])
        g[i], terms[i] = v, w
    # the rows active at z, and their side: +1 upper, -1 lower, 0 both (an equality)
    active = np.empty(r, dtype=np.int64)
    side = np.empty(r, dtype=np.int64)
    na = 0
    for i in range(r):
        gz, l1 = 0.0, 0.0
        for t in range(d):
            gz += G[i, t] * z[t]
            l1 += abs(G[i, t])
        bound = 0.0
        if math.isfinite(upper[i]):
            bound = _max(bound, abs(upper[i]))
        if math.isfinite(lower[i]):
            bound = _max(bound, abs(lower[i]))
        tol = _min(feas_atol + feas_rtol * _max(bound, l1 * zmax), feas_cap)
        up = math.isfinite(upper[i]) and upper[i] - gz <= tol
        lo = math.isfinite(lower[i]) and gz - lower[i] <= tol
        if up or lo:
            active[na] = i
            side[na] = 0 if (up and lo) else (1 if up else -1)
            na += 1
    keep = np.ones(na, dtype=np.bool_)
    worst = math.inf
    for _ in range(na + 1):
        k = p
        for j in range(na):
            if keep[j]:
                k += 1
        C = np.empty((k, d))
        rowside = np.zeros(k, dtype=np.int64)
        where = np.full(k, -1, dtype=np.int64)
        for i in range(p):
            C[i, :] = A[i, :]
        row = p
        for j in range(na):
            if keep[j]:
                C[row, :] = G[active[j], :]
                rowside[row], where[row] = side[j], j
                row += 1
        y = np.zeros(k)
        _fit_multipliers(C, g, y)
        ymax = 0.0
        for i in range(k):
            ymax = _max(ymax, abs(y[i]))
        stationarity = 0.0
        for t in range(d):
            v, w = g[t], terms[t]
            for i in range(k):
                v += C[i, t] * y[i]
                w += abs(C[i, t]) * abs(y[i])
            stationarity = _max(stationarity, abs(v) / (kkt_atol + kkt_rtol * w))
        size = kkt_atol + kkt_rtol * ymax
        wrong, drop = 0.0, -1
        for i in range(p, k):
            signed = y[i] * rowside[i]
            if -signed / size > wrong:
                wrong, drop = -signed / size, where[i]
        worst = _max(stationarity, wrong)
        if not wrong > 1.0 or not math.isfinite(worst):
            return worst
        keep[drop] = False  # the worst row leaves: it may be active with a zero multiplier
    return worst


def kkt_error(P: FloatArray, q: FloatArray, A: FloatArray, G: FloatArray, lower: FloatArray,
              upper: FloatArray, z: FloatArray, feas_atol: float, feas_rtol: float,
              feas_cap: float, kkt_atol: float, kkt_rtol: float) -> float:
    """The guard's KKT certificate ([`qprender.guard.kkt_error()`][qprender.guard.kkt_error]),
    compiled."""
    return float(_kkt_error(P, q, A, G, lower, upper, z, feas_atol, feas_rtol, feas_cap,
                            kkt_atol, kkt_rtol))
