"""Compiled kernels of the batched loop: the built-in strategies' QPs solved over a batch of
states, into the caller's arrays.

[`render_rows()`][qprender.kernels.batch.render_rows] is, for each state b of the batch,
one rendering step of [`BatchRenderer`][qprender.batch.render.BatchRenderer]: the
strategy's terms, the equality-only optimum z₀ and the command family W from their KKT
systems, the exact clip into the saturation and tank box, the rendered and proxy torques.
The per-state [`Renderer`][qprender.Renderer] (numpy, the closed-form backend) is the oracle
in tests/test_batch.py (within 1e-9 relative: two eliminations of the same small
systems). The systems are solved by Gaussian elimination with partial pivoting (the
renderer's own, `qprender.kernels.compiled`); nothing is allocated per state.

Compiled eagerly with ``cache=True`` when this module is imported (the batch engine imports
it when it is made, never inside a period).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numba import types

from .compiled import _kkt, _solve_in_place
from .safety import FLAG_NON_FINITE  # one bit for a non-finite command, either kernel

#: Strategy codes of `render_rows()`.
FORCE_SPACE, OPERATIONAL_SPACE, ACTUATOR_SPACE, ACTUATOR_SPACE_FIXED, NAIVE = range(5)
#: A tank bound smaller than this [N or N·m] is 0 (the tank's own FORCE_FLOOR).
TANK_FLOOR = 1e-9
#: Flag bits of a state the kernel did not render exactly.
FLAG_TARGET, FLAG_DEGENERATE, FLAG_COUPLED, FLAG_SINGULAR = 1, 2, 4, 16

# inputs: read-only float64 of any layout (a writable or C-ordered array passes without a
# conversion); outputs: writable
_B = types.Array(types.float64, 1, "A")
_B2 = types.Array(types.float64, 2, "A")
_B3 = types.Array(types.float64, 3, "A")
_R1 = types.Array(types.float64, 1, "A", readonly=True)
_R2 = types.Array(types.float64, 2, "A", readonly=True)
_R3 = types.Array(types.float64, 3, "A", readonly=True)
_I1 = types.Array(types.int64, 1, "A")
_F = types.float64


@numba.njit(cache=True, nogil=True)
def _terms(kind: int, m: int, J: Any, x: Any, x_d: Any, K_i: Any, k_bar: float, k_q: Any,
           K_st: Any, P: Any, q: Any, A: Any, b: Any, M: Any, c: Any, gamma_d: Any
           ) -> tuple[int, int]:
    """One state's QP into the scratch arrays (their leading d×d, p×d, m×d blocks):
    returns (d, p)."""
    n = x.shape[0]
    for i in range(n):
        gamma_d[i] = K_i[i] * (x_d[i] - x[i])
    if kind == NAIVE:
        d, p = m, 0
        for i in range(m):
            s = 0.0
            for j in range(n):
                s += J[j, i] * gamma_d[j]
            for j in range(m):
                P[i, j] = 1.0 if i == j else 0.0
                M[i, j] = 1.0 if i == j else 0.0
            q[i] = -s
            c[i] = 0.0
        return d, p
    d = n
    if kind in (ACTUATOR_SPACE, ACTUATOR_SPACE_FIXED):
        p = 0
        col = 0.0
        for i in range(n):
            s = 0.0
            for k in range(n):
                s += J[k, i] * (x_d[k] - x[k])
            q[i] = -s
            for j in range(n):
                s = 0.0
                for k in range(n):
                    s += J[k, i] * J[k, j]
                P[i, j] = s
        if kind == ACTUATOR_SPACE:
            for j in range(m):
                norm = 0.0
                for k in range(n):
                    norm += J[k, j] * J[k, j]
                col += math.sqrt(norm)
            col /= m
        for i in range(m):
            for j in range(n):
                M[i, j] = 0.0
            M[i, i] = k_bar * col * col if kind == ACTUATOR_SPACE else k_q[i]
            c[i] = 0.0
        return d, p
    p = n - m
    for i in range(n):
        for j in range(n):
            P[i, j] = 1.0 if i == j else 0.0
    if kind == FORCE_SPACE:
        for i in range(n):
            q[i] = -gamma_d[i]
        for i in range(p):
            for j in range(n):
                A[i, j] = J[j, m + i]
            b[i] = 0.0
        for i in range(m):
            for j in range(n):
                M[i, j] = J[j, i]
            c[i] = 0.0
        return d, p
    # operational space: A = J_pᵀ K_st, b = A x, M = J_aᵀ K_i, c = −M x
    for i in range(n):
        q[i] = -x_d[i]
    for i in range(p):
        s_b = 0.0
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += J[k, m + i] * K_st[k, j]
            A[i, j] = s
        for j in range(n):
            s_b += A[i, j] * x[j]
        b[i] = s_b
    for i in range(m):
        s_c = 0.0
        for j in range(n):
            M[i, j] = J[j, i] * K_i[j]
            s_c += M[i, j] * x[j]
        c[i] = -s_c
    return d, p


@numba.njit(cache=True, nogil=True)
def _optimum(P: Any, q: Any, A: Any, b: Any, M: Any, d: int, p: int, m: int, K: Any,
             rhs: Any, z0: Any) -> bool:
    """z₀ = argmin ½zᵀPz + qᵀz s.t. A z = b into z0[:d]; False when the KKT system is
    singular."""
    k = _kkt(P, A, M, d, p, m, False, K)
    for i in range(d):
        rhs[i, 0] = -q[i]
    for i in range(p):
        rhs[d + i, 0] = b[i]
    ok = _solve_in_place(K[:k, :k], rhs[:k, :1])
    for i in range(d):
        z0[i] = rhs[i, 0]
    return ok


@numba.njit(cache=True, nogil=True)
def _family(P: Any, A: Any, M: Any, d: int, p: int, m: int, K: Any, rhs: Any,
            W: Any) -> bool:
    """W = ∂z/∂τ (d, m) along the optimal family into W's leading block."""
    k = _kkt(P, A, M, d, p, m, True, K)
    for i in range(k):
        for j in range(m):
            rhs[i, j] = 0.0
    for j in range(m):
        rhs[d + p + j, j] = 1.0
    ok = _solve_in_place(K[:k, :k], rhs[:k, :m])
    for i in range(d):
        for j in range(m):
            W[i, j] = rhs[i, j]
    return ok


@numba.njit(cache=True, nogil=True)
def _transposed(J: Any, tau: Any, m: int, K: Any, rhs: Any, out: Any) -> bool:
    """γ = J⁻ᵀ [τ; 0] into out."""
    n = J.shape[0]
    for i in range(n):
        for j in range(n):
            K[i, j] = J[j, i]
        rhs[i, 0] = tau[i] if i < m else 0.0
    ok = _solve_in_place(K[:n, :n], rhs[:n, :1])
    for i in range(n):
        out[i] = rhs[i, 0]
    return ok


@numba.njit(cache=True, nogil=True)
def _norm_1(A: Any, n: int) -> float:
    """The 1-norm of A's leading n×n block: its largest column sum of |a_ij|."""
    norm = 0.0
    for j in range(n):
        s = 0.0
        for i in range(n):
            s += abs(A[i, j])
        norm = max(norm, s)
    return norm


@numba.njit(cache=True, nogil=True)
def _rcond(J: Any, K: Any, rhs: Any) -> float:
    """1/(‖J‖₁‖J⁻¹‖₁), 0 when J is singular."""
    n = J.shape[0]
    norm = _norm_1(J, n)
    for i in range(n):
        for j in range(n):
            K[i, j] = J[i, j]
            rhs[i, j] = 1.0 if i == j else 0.0
    if not _solve_in_place(K[:n, :n], rhs[:n, :n]):
        return 0.0
    inv = _norm_1(rhs, n)
    if norm == 0.0 or not math.isfinite(inv) or inv == 0.0:
        return 0.0
    return 1.0 / (norm * inv)


_C = types.Array(types.int64, 1, "A", readonly=True)


@numba.njit((_C, types.int64, _R3, _R2, _R2, _R2, _R1, _R2, _R3, _R2,
             _C, _R2, _R2, _R2, _B, _R1, _R1, _F, _F, _F, _F, types.boolean,
             _B2, _B2, _B2, _B2, _B2, _B2, _B, _I1), cache=True, nogil=True)
def render_rows(kinds: Any, m: int, J: Any, x: Any, x_d: Any, K_i: Any, k_bar: Any,
                k_q: Any, K_st: Any, limit: Any, tank: Any, tank_margin: Any,
                increment: Any, applied: Any, energy: Any, capacity: Any,
                minimum: Any, rcond_flag: float, max_target: float, max_user: float,
                separable_rtol: float, hessian_check: bool, tau: Any, gamma_r: Any,
                gamma_d: Any, gamma_star: Any, x_proxy: Any, z_out: Any, energy_out: Any,
                flags: Any) -> None:
    """One rendering step of every state b of a batch (see the module docstring).

    Args:
        kinds: each state's strategy (`FORCE_SPACE` …), (B,). m: actuators of a state.
        J: (B, n, n). x, x_d: (B, n). K_i: K_i's diagonal (B, n). k_bar: the mean
            rendering stiffness (B,) (ActuatorSpace's K_q from J). k_q: a fixed K_q (B, m).
        K_st: OperationalSpace's user stiffness (B, n, n). limit: the saturation (B, m).
        tank: whether an energy tank bounds each state's commands (B,): its margin δ
            (B, m), this step's stroke increments and the commands that acted over the
            last period (B, m) (booked first), its level ``energy`` (B,, updated in
            place), its capacity and minimum (B,) [J].
        rcond_flag, max_target, max_user, separable_rtol: the flags' thresholds.
        hessian_check: check that WᵀPW is diagonal (more than one actuator).
        tau, gamma_r, gamma_d, gamma_star, x_proxy (NaN without a pose variable), z_out
            (B, d): written. energy_out (B,): the tank's level (NaN without one).
        flags (B,): written, 0 for a state rendered exactly (else `FLAG_TARGET` …).
    """
    B, n = x.shape
    kk = 2 * n + m
    P, A, M = np.empty((n, n)), np.empty((n, n)), np.empty((m, n))
    q, b, c = np.empty(n), np.empty(n), np.empty(m)
    K, rhs = np.empty((kk, kk)), np.empty((kk, max(kk, n)))
    z0, W, t0, lo, hi = np.empty(n), np.empty((n, m)), np.empty(m), np.empty(m), np.empty(m)
    for s in range(B):
        flag = 0
        kind = kinds[s]
        for i in range(n):
            if not abs(x_d[s, i]) < max_target:
                flag |= FLAG_TARGET
        if kind == OPERATIONAL_SPACE:
            for i in range(n):
                for j in range(n):
                    if not abs(K_st[s, i, j]) < max_user:
                        flag |= FLAG_TARGET
        if _rcond(J[s], K, rhs) < rcond_flag:
            flag |= FLAG_DEGENERATE
        if tank[s]:
            delta = 0.0
            for i in range(m):
                delta += applied[s, i] * increment[s, i]
            energy[s] = min(capacity[s], energy[s] - delta)
        d, p = _terms(kind, m, J[s], x[s], x_d[s] if (flag & FLAG_TARGET) == 0 else x[s],
                      K_i[s], k_bar[s], k_q[s], K_st[s], P, q, A, b, M, c, gamma_d[s])
        ok = _optimum(P, q, A, b, M, d, p, m, K, rhs, z0)
        ok = _family(P, A, M, d, p, m, K, rhs, W) and ok
        if not ok:
            flag |= FLAG_SINGULAR
        for i in range(m):
            v = c[i]
            for j in range(d):
                v += M[i, j] * z0[j]
            t0[i] = v
            lo[i], hi[i] = -limit[s, i], limit[s, i]
        if tank[s]:
            budget = max(energy[s] - minimum[s], 0.0) / m
            for i in range(m):
                up = budget / tank_margin[s, i]
                down = budget / -tank_margin[s, i]
                up = 0.0 if up < TANK_FLOOR else up
                down = 0.0 if down > -TANK_FLOOR else down
                lo[i], hi[i] = max(lo[i], down), min(hi[i], up)
        if hessian_check and m > 1:
            diagonal, off = 0.0, 0.0
            for i in range(m):
                for j in range(m):
                    h = 0.0
                    for k in range(d):
                        for t in range(d):
                            h += W[k, i] * P[k, t] * W[t, j]
                    if i == j:
                        diagonal = max(diagonal, abs(h))
                    else:
                        off = max(off, abs(h))
            if not off <= separable_rtol * (diagonal if diagonal > 0 else 1.0):
                flag |= FLAG_COUPLED
        for j in range(d):
            v = z0[j]
            for i in range(m):
                clipped = min(max(t0[i], lo[i]), hi[i])
                v += W[j, i] * (clipped - t0[i])
            z_out[s, j] = v
        finite = True
        for i in range(m):
            v = c[i]
            for j in range(d):
                v += M[i, j] * z_out[s, j]
            v = min(max(v, -limit[s, i]), limit[s, i])
            tau[s, i] = v
            finite = finite and math.isfinite(v)
        finite = _transposed(J[s], tau[s], m, K, rhs, gamma_r[s]) and finite
        for i in range(n):
            finite = finite and math.isfinite(gamma_r[s, i])
            if kind == FORCE_SPACE:
                gamma_star[s, i] = z_out[s, i]
            elif kind == OPERATIONAL_SPACE:
                gamma_star[s, i] = K_i[s, i] * (z_out[s, i] - x[s, i])
            else:
                gamma_star[s, i] = gamma_r[s, i]
            x_proxy[s, i] = z_out[s, i] if kind == OPERATIONAL_SPACE else math.nan
        for j in range(d):
            finite = finite and math.isfinite(z_out[s, j])
        if not finite:
            flag |= FLAG_NON_FINITE
        energy_out[s] = energy[s] if tank[s] else math.nan
        flags[s] = flag


@numba.njit((_C, types.int64, _R3, _R2, _R2, _R1, _R2, _R3, _B3), cache=True,
            nogil=True)
def stiffness_rows(kinds: Any, m: int, J: Any, x: Any, K_i: Any, k_bar: Any, k_q: Any,
                   K_st: Any, R: Any) -> None:
    """R (B, n, n) with γ_r = R (x_d − x) of each state's equality-only closed form, column
    by column (x_d = x + e_j), as [`qprender.passivity.rendered_stiffness`][] does."""
    B, n = x.shape
    kk = 2 * n + m
    P, A, M = np.empty((n, n)), np.empty((n, n)), np.empty((m, n))
    q, b, c, g = np.empty(n), np.empty(n), np.empty(m), np.empty(n)
    K, rhs = np.empty((kk, kk)), np.empty((kk, max(kk, n)))
    z0, t, x_d, col = np.empty(n), np.empty(m), np.empty(n), np.empty(n)
    for s in range(B):
        for j in range(n):
            for i in range(n):
                x_d[i] = x[s, i]
            x_d[j] += 1.0
            d, p = _terms(kinds[s], m, J[s], x[s], x_d, K_i[s], k_bar[s], k_q[s], K_st[s], P, q,
                          A, b, M, c, g)
            _optimum(P, q, A, b, M, d, p, m, K, rhs, z0)
            for i in range(m):
                v = c[i]
                for k in range(d):
                    v += M[i, k] * z0[k]
                t[i] = v
            _transposed(J[s], t, m, K, rhs, col)
            for i in range(n):
                R[s, i, j] = col[i]


@numba.njit((_R3, _R2, types.int64, _B2), cache=True, nogil=True)
def transposed_rows(J: Any, tau: Any, m: int, out: Any) -> None:
    """γ = J⁻ᵀ [τ; 0] of every state: J (B, n, n), τ (B, m) → out (B, n) (NaN where J is
    singular)."""
    B, n = out.shape
    K, rhs = np.empty((n, n)), np.empty((n, 1))
    for s in range(B):
        if not _transposed(J[s], tau[s], m, K, rhs, out[s]):
            for i in range(n):
                out[s, i] = math.nan


for _kernel in (render_rows, stiffness_rows, transposed_rows):
    _kernel.disable_compile()  # another argument type is an error, never a compilation
