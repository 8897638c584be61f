"""The surrogate finger's closure, compiled: forward kinematics, the Jacobian and the pad
forces over rows (one finger of one trial per row).

The model and its equations are `qprender.kinematics.surrogate_finger`'s (lengths in
mm and angles in rad inside, as there). Each row has its parameters (`parameters()`,
`NPARAM` values), its warm-start cache (`NCACHE` values: the last forward
solution with ∂x/∂q there, and the last pose) and a scratch row for the hinges; the forward
solve is Newton on the closure from the first-order prediction of the last solution, then
from the start itself, then the closed form, exactly as the Python form it replaced, which
``tests/finger_oracle.py`` keeps as the oracle (bit for bit). Each function writes into the
arrays it is given and returns nothing but a status per row (`OK`,
`BEYOND_STROKE`, `NO_SOLUTION`, `OUTSIDE`, `SINGULAR`): the caller
raises the errors.

Compiled eagerly with ``cache=True`` on import;
[`SurrogateFinger`][qprender.kinematics.SurrogateFinger]
imports this module when it is made, never inside a period.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numba import types

from ..arrays import FloatArray

#: Indices of a parameter row [mm, rad].
(L1, CRANK, LEVER, LEVER2, OFFSET, AX, AY, RHO0, RHO1, BETA0, BETA1, H0, H1, ALPHA, D2, R,
 PSI, BRANCH, LO0, LO1, HI0, HI1, TOL, MAX_ITER, L1_M) = range(25)
NPARAM = 25
#: Indices of a cache row: whether a solution is kept, its input (l_x [mm], q_B), its pose,
#: ∂x/∂q there (row-major, per mm and per rad), and the last pose returned.
SOLVED, CQ0, CQ1, CX0, CX1, J00, J01, J10, J11, LAST0, LAST1 = range(11)
NCACHE = 11
#: Values of a hinge row: R1, R2, their derivatives along l_x and q_B, and the crank's
#: tip B (for drawing).
NHINGE = 14
#: Row statuses.
OK, BEYOND_STROKE, NO_SOLUTION, OUTSIDE, SINGULAR = range(5)

_MM = 1e-3  # m per mm

_V = types.Array(types.float64, 1, "A", readonly=True)
_M = types.Array(types.float64, 2, "A", readonly=True)
_WM = types.Array(types.float64, 2, "A")
_W3 = types.Array(types.float64, 3, "A")
_S = types.Array(types.int64, 1, "A")


def parameters(L1_mm: float, crank: float, lever: float, stroke_offset: float,
               A: Any, rho: Any, beta: Any, h: Any, alpha: float, d2: float, R_: float,
               psi: float, branch: float, bounds: Any, tol: float, max_iter: int,
               L1_m: float) -> FloatArray:
    """One parameter row from the model's quantities (mm, rad)."""
    (lo0, lo1), (hi0, hi1) = bounds
    row = np.empty(NPARAM)
    row[[L1, CRANK, LEVER, LEVER2, OFFSET]] = L1_mm, crank, lever, lever**2, stroke_offset
    row[[AX, AY, RHO0, RHO1, BETA0, BETA1, H0, H1]] = *A, *rho, *beta, *h
    row[[ALPHA, D2, R, PSI, BRANCH]] = alpha, d2, R_, psi, branch
    row[[LO0, LO1, HI0, HI1, TOL, MAX_ITER, L1_M]] = lo0, lo1, hi0, hi1, tol, max_iter, L1_m
    return row


def empty_cache(rows: int = 1) -> FloatArray:
    """Cache rows with no solution kept and the last pose at 0."""
    return np.zeros((rows, NCACHE))


@numba.njit(cache=True, nogil=True)
def _theta(p: Any, l_mm: float) -> tuple[bool, float, float]:
    """(inside the slider-crank, θ, dθ/dl_x [rad/mm])."""
    L = l_mm + p[OFFSET]
    c = (L * L - p[D2] - p[LEVER2]) / (2.0 * p[LEVER] * p[R])
    if not -1.0 < c < 1.0:
        return False, 0.0, 0.0
    theta = p[PSI] - p[ALPHA] + p[BRANCH] * math.acos(c)
    dtheta = -p[BRANCH] / math.sqrt(1.0 - c * c) * L / (p[LEVER] * p[R])
    return True, theta, dtheta


@numba.njit(cache=True, nogil=True)
def _hinges(p: Any, l_mm: float, qb: float, H: Any) -> bool:
    """R1, R2 and their derivatives into ``H``; False beyond the slider-crank."""
    inside, th, dth = _theta(p, l_mm)
    if not inside:
        return False
    crank = p[CRANK]
    Bx = p[AX] + crank * math.cos(th)
    By = p[AY] + crank * math.sin(th)
    dBx, dBy = -crank * math.sin(th), crank * math.cos(th)
    H[12], H[13] = Bx, By
    for i in range(2):
        a = th + qb + p[BETA0 + i]
        r = p[RHO0 + i]
        ca, sa = math.cos(a), math.sin(a)
        H[2 * i], H[2 * i + 1] = Bx + r * ca, By + r * sa
        H[4 + 2 * i], H[5 + 2 * i] = (dBx - r * sa) * dth, (dBy + r * ca) * dth
        H[8 + 2 * i], H[9 + 2 * i] = -r * sa, r * ca
    return True


@numba.njit(cache=True, nogil=True)
def _evaluate(p: Any, H: Any, x0: float, x1: float) -> tuple[float, float, float, float,
                                                             float, float, float, float]:
    """Φ1, Φ2, c1, c2 [mm] and Φ_q row-major at the pose (x0, x1), from the hinges."""
    q1, phi = x0, x0 + x1
    c1q, s1q, cph, sph = math.cos(q1), math.sin(q1), math.cos(phi), math.sin(phi)
    L1_ = p[L1]
    vx, vy = H[2] - L1_ * c1q, H[3] + L1_ * s1q  # R2 − P
    f1 = s1q * H[0] + c1q * H[1] - p[H0]
    f2 = sph * vx + cph * vy - p[H1]
    c1 = c1q * H[0] - s1q * H[1]
    c2 = cph * vx - sph * vy
    a = s1q * H[4] + c1q * H[5]
    b = s1q * H[8] + c1q * H[9]
    c = sph * H[6] + cph * H[7]
    d = sph * H[10] + cph * H[11]
    return f1, f2, c1, c2, a, b, c, d


@numba.njit(cache=True, nogil=True)
def _inside(p: Any, x0: float, x1: float) -> bool:
    inside: bool = p[LO0] <= x0 <= p[HI0] and p[LO1] <= x1 <= p[HI1]
    return inside


@numba.njit(cache=True, nogil=True)
def _newton(p: Any, H: Any, x0: float, x1: float, cache: Any, q0: float, q1: float,
            out: Any) -> bool:
    """Newton on x from (x0, x1); on the physical branch (both sliders > 0, inside the
    workspace) its solution goes into ``out`` and, with ∂x/∂q, into ``cache``."""
    L1_ = p[L1]
    for _ in range(int(p[MAX_ITER])):
        f1, f2, c1, c2, a, b, c, d = _evaluate(p, H, x0, x1)
        coupling = c2 + L1_ * math.cos(x1)
        residual = abs(f1)
        if abs(f2) > residual:
            residual = abs(f2)
        if residual <= p[TOL]:
            if not (c1 > 0 and c2 > 0 and _inside(p, x0, x1)):
                return False
            j00, j01 = -a / c1, -b / c1
            cache[SOLVED], cache[CQ0], cache[CQ1], cache[CX0], cache[CX1] = 1.0, q0, q1, x0, x1
            cache[J00], cache[J01] = j00, j01
            cache[J10], cache[J11] = (-c - coupling * j00) / c2, (-d - coupling * j01) / c2
            out[0], out[1] = x0, x1
            return True
        if abs(c1) < 1e-9 or abs(c2) < 1e-9:
            return False
        d1 = f1 / c1
        d2 = (f2 - coupling * d1) / c2
        x0, x1 = x0 - d1, x1 - d2
        if not (math.isfinite(x0) and math.isfinite(x1)):
            return False
    return False


@numba.njit(cache=True, nogil=True)
def _angle(vx: float, vy: float, h: float) -> tuple[bool, float]:
    r = math.hypot(vx, vy)
    if r <= abs(h):
        return False, 0.0
    return True, math.asin(h / r) - math.atan2(vy, vx)


@numba.njit(cache=True, nogil=True)
def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@numba.njit(cache=True, nogil=True)
def _closed_form(p: Any, H: Any, out: Any) -> bool:
    """The closure's closed form (each row a·sin + b·cos = h, the slider on the phalanx)."""
    ok, q1 = _angle(H[0], H[1], p[H0])
    if not ok:
        return False
    Px, Py = p[L1] * math.cos(q1), p[L1] * -math.sin(q1)
    ok, phi = _angle(H[2] - Px, H[3] - Py, p[H1])
    if not ok:
        return False
    out[0], out[1] = _wrap(q1), _wrap(phi - q1)
    return True


@numba.njit(cache=True, nogil=True)
def _forward_row(p: Any, q: Any, start: Any, use_last: bool, cache: Any, H: Any,
                 out: Any) -> int:
    q0, q1 = q[0] / _MM, q[1]
    if not _hinges(p, q0, q1, H):
        return BEYOND_STROKE
    s0, s1 = (cache[LAST0], cache[LAST1]) if use_last else (start[0], start[1])
    e0, e1 = s0, s1  # the first-order prediction when the start is the last solution
    if cache[SOLVED] != 0.0 and s0 == cache[CX0] and s1 == cache[CX1]:
        dl, db = q0 - cache[CQ0], q1 - cache[CQ1]
        e0 = cache[CX0] + cache[J00] * dl + cache[J01] * db
        e1 = cache[CX1] + cache[J10] * dl + cache[J11] * db
    found = _newton(p, H, e0, e1, cache, q0, q1, out)
    if not found and cache[SOLVED] != 0.0:
        found = _newton(p, H, s0, s1, cache, q0, q1, out)
    if not found:
        cache[SOLVED] = 0.0
        found = _closed_form(p, H, out)
    if not found:
        return NO_SOLUTION
    if not _inside(p, out[0], out[1]):
        return OUTSIDE
    cache[LAST0], cache[LAST1] = out[0], out[1]
    return OK


@numba.njit(cache=True, nogil=True)
def _jacobian_row(p: Any, q0: float, q1: float, x0: float, x1: float, c: Any, H: Any,
                  J: Any) -> int:
    """J of one row at (l_x [mm], q_B), (x0, x1) into ``J`` (2×2), as `jacobian_rows()`."""
    if c[SOLVED] != 0.0 and c[CQ0] == q0 and c[CQ1] == q1 and c[CX0] == x0 and c[CX1] == x1:
        j00, j01, j10, j11 = c[J00], c[J01], c[J10], c[J11]
    else:
        if not _hinges(p, q0, q1, H):
            return BEYOND_STROKE
        _, _, c1, c2, a, b, cc, d = _evaluate(p, H, x0, x1)
        if c1 == 0.0 or c2 == 0.0:
            return SINGULAR
        coupling = c2 + p[L1] * math.cos(x1)
        j00, j01 = -a / c1, -b / c1
        j10, j11 = (-cc - coupling * j00) / c2, (-d - coupling * j01) / c2
    J[0, 0], J[0, 1], J[1, 0], J[1, 1] = j00 / _MM, j01, j10 / _MM, j11
    return OK


@numba.njit((_M, _M, _M, types.boolean, _WM, _WM, _WM, _S), cache=True, nogil=True)
def forward_rows(P: Any, q: Any, start: Any, use_last: bool, cache: Any, H: Any, x: Any,
                 status: Any) -> None:
    """x of every row from q = (l_x [m], q_B [rad]), from ``start`` (or, with
    ``use_last``, the row's last pose); the status of each in ``status``."""
    for r in range(q.shape[0]):
        status[r] = _forward_row(P[r], q[r], start[r], use_last, cache[r], H[r], x[r])


@numba.njit((_M, _M, _M, _WM, _WM, _W3, _S), cache=True, nogil=True)
def jacobian_rows(P: Any, q: Any, x: Any, cache: Any, H: Any, J: Any, status: Any) -> None:
    """J = ∂x/∂q [rad/m, rad/rad] of every row at (q, x): the forward solve's own ∂x/∂q
    when (q, x) is its solution, else from the closure there."""
    for r in range(q.shape[0]):
        status[r] = _jacobian_row(P[r], q[r, 0] / _MM, q[r, 1], x[r, 0], x[r, 1], cache[r],
                                  H[r], J[r])


@numba.njit((_M, _M, _M, _WM, _WM, _S), cache=True, nogil=True)
def closure_rows(P: Any, q_mm: Any, x: Any, H: Any, out: Any, status: Any) -> None:
    """The closure's residual Φ [mm], the slider travels (c1, c2) [mm] and Φ_q (row-major)
    at (q, x) of every row, q = (l_x [mm], q_B): ``out`` has 8 columns."""
    for r in range(q_mm.shape[0]):
        if not _hinges(P[r], q_mm[r, 0], q_mm[r, 1], H[r]):
            status[r] = BEYOND_STROKE
            continue
        values = _evaluate(P[r], H[r], x[r, 0], x[r, 1])
        for i in range(8):
            out[r, i] = values[i]
        status[r] = OK


@numba.njit((_M, _M, _WM, _WM, _S), cache=True, nogil=True)
def closed_form_rows(P: Any, q_mm: Any, H: Any, x: Any, status: Any) -> None:
    """The closure's closed form at q = (l_x [mm], q_B) of every row (no warm start, no
    workspace check)."""
    for r in range(q_mm.shape[0]):
        if not _hinges(P[r], q_mm[r, 0], q_mm[r, 1], H[r]):
            status[r] = BEYOND_STROKE
        elif not _closed_form(P[r], H[r], x[r]):
            status[r] = NO_SOLUTION
        else:
            status[r] = OK


@numba.njit((_M, _M, _M, _M, _WM, _WM, _S), cache=True, nogil=True)
def pad_forces_rows(P: Any, q: Any, x: Any, gamma: Any, H: Any, F: Any,
                    status: Any) -> None:
    """The normal slider forces (F1, F2) [N] that transmit γ [N·m], every row."""
    for r in range(q.shape[0]):
        p = P[r]
        if not _hinges(p, q[r, 0] / _MM, q[r, 1], H[r]):
            status[r] = BEYOND_STROKE
            continue
        _, _, c1, c2, _, _, _, _ = _evaluate(p, H[r], x[r, 0], x[r, 1])
        c1, c2 = c1 * _MM, c2 * _MM
        F2 = gamma[r, 1] / c2
        F[r, 0] = (gamma[r, 0] - F2 * (c2 + p[L1_M] * math.cos(x[r, 1]))) / c1
        F[r, 1] = F2
        status[r] = OK


_I2 = types.Array(types.int64, 2, "A", readonly=True)
#: Rows of `force_source_period_rows()`'s scratch: f, q̇, q_new, x_new (n each), and
#: three 2-vectors (a row's start pose, its solution, its input joints).
PERIOD_SCRATCH = 7
_W = types.Array(types.float64, 1, "A")


@numba.njit(cache=True, nogil=True)
def _np_max0(a: float) -> float:
    """numpy.maximum(a, 0.0): a unless 0.0 is larger (a NaN or a −0.0 stays)."""
    return a if (a >= 0.0 or a != a) else 0.0


_S2 = types.Array(types.int64, 2, "A")


_V3 = types.Array(types.float64, 3, "A", readonly=True)


@numba.njit((_M, _WM, _I2, _I2, _I2, _W, _W, _W, _V, types.float64, types.float64,
             _V3, _V, _V, _V, types.float64, _V, types.boolean, _V, _M, _W, _W, _W, _W,
             _W3, _WM, _S, _S2, _WM, _S, _WM), cache=True, nogil=True)
def force_source_period_rows(P: Any, cache: Any, q_rows: Any, x_rows: Any, trials: Any,
                             q: Any, x: Any, tau: Any, command: Any, alpha: float, h: float,
                             K: Any, rest: Any, lower: Any, upper: Any, stop_k: float,
                             D: Any, relaxed: bool, user_k: Any, referents: Any,
                             works: Any, gamma_dev: Any, gamma_u: Any, ldot: Any, J: Any,
                             H: Any, status: Any, result: Any, lu: Any, swap: Any,
                             scratch: Any) -> None:
    """One control period (``referents.shape[0]`` explicit substeps) of a batch of
    force-source devices of surrogate fingers, each under a user who is a spring to a
    referent ([`UserSpring`][qprender.sim.finger.UserSpring]), as
    `qprender.sim.Simulator._substep()` takes each: J of every finger at (q, x) and its LU
    with LAPACK's partial pivoting and reciprocal scaling; the user's torque k (x_r − x), the
    finger's −K (x − x₀) + γ_stop (K: each row's 2×2 block (rows, 2, 2); a diagonal one
    gives −K_j (x_j − x₀_j) exactly); the actuator force's lag; the device torque
    γ = J⁻ᵀ[τ; 0], ẋ = (f + γ)/D, q̇ = J⁻¹ẋ; the actuator work; q + h·q̇ and its forward
    kinematics from x (a finger that fails it keeps its whole device's last state: a
    kinematic fault).

    The batch's trials are independent devices: trial b owns the rows, joints (its q and x
    entries, actuated inputs first) and actuators from ``trials[b]`` to ``trials[b + 1]``
    (each a (row, joint, actuator) start; a device of one trial is ``[[0, 0, 0], [k, n,
    m]]``), and a trial that fails stops there without stopping the others. ``q``, ``x``,
    ``tau`` and ``works`` are updated in place; ``result[b]`` = (substeps done, 0 / 1 a
    singular J / 2 a failed Jacobian (``status`` of its row says why), kinematic faults).
    ``lu`` (k, 4), ``swap`` (k,) and ``scratch`` (`PERIOD_SCRATCH`, ≥ max(n, 2)) are the
    call's working memory, kept by the caller (the call allocates nothing)."""
    # lu: a00, a01, l10, u11 after the pivoting; swap: the rows were exchanged
    f, qdot, q_new, x_new = scratch[0], scratch[1], scratch[2], scratch[3]
    start, out, qr = scratch[4], scratch[5], scratch[6]
    for b in range(trials.shape[0] - 1):
        r0, r1 = trials[b, 0], trials[b + 1, 0]
        j0, j1 = trials[b, 1], trials[b + 1, 1]
        a0, a1 = trials[b, 2], trials[b + 1, 2]
        result[b, 0], result[b, 1], result[b, 2] = 0, 0, 0
        for step in range(referents.shape[0]):
            failed = False
            for r in range(r0, r1):
                ia, ip, i0, i1 = q_rows[r, 0], q_rows[r, 1], x_rows[r, 0], x_rows[r, 1]
                st = _jacobian_row(P[r], q[ia] / _MM, q[ip], x[i0], x[i1], cache[r], H[r],
                                   J[r])
                if st != OK:
                    status[r], result[b, 1] = st, 2
                    failed = True
                    break
                Jr = J[r]
                a00, a01, a10, a11 = Jr[0, 0], Jr[0, 1], Jr[1, 0], Jr[1, 1]
                swap[r] = abs(a10) > abs(a00)
                if swap[r] != 0:
                    a00, a01, a10, a11 = a10, a11, a00, a01
                if a00 == 0.0:
                    result[b, 1] = 1
                    failed = True
                    break
                l10 = a10 * (1.0 / a00)
                u11 = a11 - l10 * a01
                if u11 == 0.0:
                    result[b, 1] = 1
                    failed = True
                    break
                lu[r, 0], lu[r, 1], lu[r, 2], lu[r, 3] = a00, a01, l10, u11
            if failed:
                break
            for j in range(j0, j1):
                gamma_u[j] = 0.0 if relaxed else user_k[j] * (referents[step, j] - x[j])
            for r in range(r0, r1):  # the finger's passive torque: −K_r (x − x₀) + γ_stop
                i0, i1 = x_rows[r, 0], x_rows[r, 1]
                d0, d1 = x[i0] - rest[i0], x[i1] - rest[i1]
                for a in range(2):
                    j = i0 if a == 0 else i1
                    stop = stop_k * (_np_max0(lower[j] - x[j]) - _np_max0(x[j] - upper[j]))
                    f[j] = gamma_u[j] + (-(K[r, a, 0] * d0 + K[r, a, 1] * d1) + stop)
            for j in range(a0, a1):
                tau[j] = tau[j] + alpha * (command[j] - tau[j])
            for r in range(r0, r1):
                ia, ip, i0, i1 = q_rows[r, 0], q_rows[r, 1], x_rows[r, 0], x_rows[r, 1]
                a00, a01, l10, u11 = lu[r, 0], lu[r, 1], lu[r, 2], lu[r, 3]
                z0 = tau[a0 + ia - j0] / a00  # Jᵀγ = [τ; 0], Jᵀ = Uᵀ Lᵀ P
                z1 = (0.0 - a01 * z0) / u11
                w0, w1 = z0 - l10 * z1, z1
                g0, g1 = (w1, w0) if swap[r] != 0 else (w0, w1)
                gamma_dev[i0], gamma_dev[i1] = g0, g1
                xd0, xd1 = (f[i0] + g0) / D[i0], (f[i1] + g1) / D[i1]
                b0, b1 = (xd1, xd0) if swap[r] != 0 else (xd0, xd1)  # P J = L U
                qd1 = (b1 - l10 * b0) / u11
                qd0 = (b0 - a01 * qd1) / a00
                qdot[ia], qdot[ip] = qd0, qd1
            for j in range(a0, a1):  # a trial's actuated inputs come first among its q
                ldot[j] = qdot[j0 + j - a0]
                works[j] = works[j] + tau[j] * qdot[j0 + j - a0] * h
            for j in range(j0, j1):
                q_new[j] = q[j] + h * qdot[j]
            fault = False
            for r in range(r0, r1):
                ia, ip, i0, i1 = q_rows[r, 0], q_rows[r, 1], x_rows[r, 0], x_rows[r, 1]
                qr[0], qr[1] = q_new[ia], q_new[ip]
                start[0], start[1] = x[i0], x[i1]
                status[r] = _forward_row(P[r], qr, start, False, cache[r], H[r], out)
                if status[r] != OK:
                    fault = True
                x_new[i0], x_new[i1] = out[0], out[1]
            if fault:
                result[b, 2] += 1  # the last valid state kept; the stops push back
            else:
                for j in range(j0, j1):
                    q[j], x[j] = q_new[j], x_new[j]
            result[b, 0] = step + 1


for _kernel in (forward_rows, jacobian_rows, closure_rows, closed_form_rows,
                pad_forces_rows, force_source_period_rows):
    _kernel.disable_compile()  # another argument type is an error, never a compilation
