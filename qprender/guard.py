"""The output guard: checks a solver's answer without trusting the solver's status.

Tolerances (stated once, used everywhere, including the tests):

- a row ``lower ≤ g z ≤ upper`` or ``a z = b`` holds when its violation is at most
  ``FEAS_ATOL + FEAS_RTOL · max(|bound|, ‖g‖₁ ‖z‖∞)`` (units of the row: N·m for torque
  rows, N for actuator rows, rad for pose rows);
- with ``verify``, an equality-only answer must be within ``OPT_ATOL + OPT_RTOL · ‖z_cf‖∞``
  of the closed form z_cf; with inequality rows, the KKT stationarity residual (multipliers
  fitted with the right signs on the active rows, independent of the solver's duals) must be
  at most ``OPT_ATOL + OPT_RTOL · max(‖Pz‖∞, ‖q‖∞)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from .problem import QP, ClosedForm, RenderProblem
from .state import FloatArray, Residuals

FEAS_ATOL = 1e-9
FEAS_RTOL = 1e-7
OPT_ATOL = 1e-9
OPT_RTOL = 1e-7


@dataclass(frozen=True)
class Verdict:
    """What the guard found. ``reason`` is empty when ``ok``."""

    ok: bool
    residuals: Residuals
    reason: str = ""


def _row_scale(G: FloatArray, z: FloatArray) -> FloatArray:
    return np.abs(G).sum(axis=1) * float(np.max(np.abs(z), initial=0.0))


def equality_violation(qp: QP, z: FloatArray) -> float:
    """max_i |A_i z − b_i| / (FEAS_ATOL + FEAS_RTOL·scale_i); ≤ 1 means every row holds."""
    if qp.A.shape[0] == 0:
        return 0.0
    res = np.abs(qp.A @ z - qp.b)
    tol = FEAS_ATOL + FEAS_RTOL * np.maximum(np.abs(qp.b), _row_scale(qp.A, z))
    return float(np.max(res / tol))


def inequality_violation(qp: QP, z: FloatArray) -> float:
    """Largest violation of lower ≤ G z ≤ upper over its tolerance; ≤ 1 means all hold."""
    if qp.G.shape[0] == 0:
        return 0.0
    gz = qp.G @ z
    scale = _row_scale(qp.G, z)
    with np.errstate(invalid="ignore"):
        over = np.where(np.isfinite(qp.upper), gz - qp.upper, -np.inf)
        under = np.where(np.isfinite(qp.lower), qp.lower - gz, -np.inf)
        bound = np.maximum(np.where(np.isfinite(qp.upper), np.abs(qp.upper), 0.0),
                           np.where(np.isfinite(qp.lower), np.abs(qp.lower), 0.0))
    tol = FEAS_ATOL + FEAS_RTOL * np.maximum(bound, scale)
    worst = np.maximum(over, under) / tol
    return float(max(np.max(worst), 0.0))


def kkt_residual(qp: QP, z: FloatArray) -> float:
    """Relative KKT stationarity residual of z, with multipliers fitted by bounded least
    squares (λ ≥ 0 on active upper rows, λ ≤ 0 on active lower rows, free on equalities).
    """
    g = qp.P @ z + qp.q
    gz = qp.G @ z
    scale_rows = FEAS_ATOL + FEAS_RTOL * np.maximum(_row_scale(qp.G, z), 1.0)
    up = np.isfinite(qp.upper) & (qp.upper - gz <= scale_rows)
    lo = np.isfinite(qp.lower) & (gz - qp.lower <= scale_rows)
    cols = [qp.A.T, qp.G[up].T, qp.G[lo].T]
    B = np.hstack(cols)
    scale = max(float(np.max(np.abs(qp.P @ z), initial=0.0)),
                float(np.max(np.abs(qp.q), initial=0.0)))
    if B.shape[1] == 0:
        return float(np.max(np.abs(g), initial=0.0)) / (OPT_ATOL + OPT_RTOL * scale)
    p = qp.A.shape[0]
    lb = np.concatenate((np.full(p, -np.inf), np.zeros(int(up.sum())),
                         np.full(int(lo.sum()), -np.inf)))
    ub = np.concatenate((np.full(p, np.inf), np.full(int(up.sum()), np.inf),
                         np.zeros(int(lo.sum()))))
    fit = lsq_linear(B, -g, bounds=(lb, ub), method="bvls", tol=1e-14)
    res = float(np.max(np.abs(B @ fit.x + g), initial=0.0))
    return res / (OPT_ATOL + OPT_RTOL * scale)


def check(
    problem: RenderProblem,
    z: FloatArray,
    verify: bool = False,
    closed_form: Callable[[], ClosedForm] | None = None,
) -> Verdict:
    """Accept or reject a decision variable z for ``problem``.

    Checks, in order: z finite; the command τ_a = M z + c finite and within the actuator
    limit; the equality rows; every inequality row; with ``verify``, optimality (distance to
    the closed form for equality-only problems, the KKT residual otherwise).
    """
    qp = problem.qp
    if z.shape != (qp.d,) or not np.all(np.isfinite(z)):
        return Verdict(False, Residuals(np.inf, np.inf), "non-finite or mis-shaped solution")
    tau = problem.actuator_map(z)
    if not np.all(np.isfinite(tau)):
        return Verdict(False, Residuals(np.inf, np.inf), "non-finite actuator command")
    eq = equality_violation(qp, z)
    ineq = inequality_violation(qp, z)
    opt: float | None = None
    if verify:
        if qp.has_inequalities:
            opt = kkt_residual(qp, z)
        else:
            cf = (closed_form or problem.closed_form)().z
            tol = OPT_ATOL + OPT_RTOL * float(np.max(np.abs(cf), initial=0.0))
            opt = float(np.max(np.abs(z - cf), initial=0.0)) / tol
    residuals = Residuals(eq, ineq, opt)
    if eq > 1.0:
        return Verdict(False, residuals, f"underactuation rows violated ({eq:.3g}× tolerance)")
    if ineq > 1.0:
        return Verdict(False, residuals, f"inequality rows violated ({ineq:.3g}× tolerance)")
    if problem.actuator_limit is not None:
        lim = problem.actuator_limit
        if np.any(np.abs(tau) > lim + FEAS_ATOL + FEAS_RTOL * lim):
            return Verdict(False, residuals, "actuator limit exceeded")
    if opt is not None and opt > 1.0:
        return Verdict(False, residuals, f"not optimal ({opt:.3g}× tolerance)")
    return Verdict(True, residuals)
