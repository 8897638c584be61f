"""The output guard: checks a solver's answer without trusting the solver's status.

Tolerances (stated once, used everywhere, including the tests):

- a row ``lower ≤ g z ≤ upper`` or ``a z = b`` holds when its violation is at most
  ``min(FEAS_ATOL + FEAS_RTOL · max(|bound|, ‖g‖₁ ‖z‖∞), FEAS_CAP)`` (units of the row: N·m
  for torque rows, N for actuator rows, rad for pose rows, J for the tank's): relative to
  the row's scale, and never more than FEAS_CAP however large z is;
- always (the hot path too), the command τ_a must be within
  ``CMD_ATOL + CMD_RTOL · max(‖τ_exact‖∞, 1 N)`` of the exact optimum's command: the
  closed form for equality-only problems, the exact per-actuator clip when the problem
  separates per actuator (one finger, a hand of one-actuator fingers with per-actuator
  rows), otherwise the refined active-set optimum below. A feasible answer of the wrong
  size or sign never reaches the actuator as ``ok``;
- with ``verify``, an equality-only answer must be within ``OPT_ATOL + OPT_RTOL · ‖z_cf‖∞``
  of the closed form z_cf; with inequality rows it must be as close to the exact optimum
  found by `refined_optimum()` (a primal active-set method started from z's near-active
  rows, independent of the solver's duals).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import kernels
from .arrays import FloatArray
from .linalg import lstsq
from .problem import QP, ClosedForm, RenderProblem
from .projection import reduce_to_actuators
from .state import Residuals

FEAS_ATOL = 1e-9
FEAS_RTOL = 1e-7
#: The largest tolerance on any row, in the row's units, however large z is.
FEAS_CAP = 1e-6
#: The command check of every step [N]: loose enough for interior-point accuracy (3e-5
#: relative was measured), tight enough that a wrong answer is never "ok".
CMD_ATOL = 1e-6
CMD_RTOL = 1e-4
OPT_ATOL = 1e-9
OPT_RTOL = 1e-7
#: Rows this close to a bound (relative) are candidates for the active set in verification.
ACTIVE_RTOL = 1e-5
#: The KKT certificate of an answer that no independent optimum checks (the closed-form
#: backend's, whose formula the command check would compare with itself): the stationarity
#: residual over the size of its terms, and each multiplier's sign.
KKT_ATOL = 1e-12
KKT_RTOL = 1e-8


@dataclass(frozen=True)
class GuardVerdict:
    """What the guard found. ``reason`` is empty when ``ok``; ``tau_a`` is the checked
    command M z + c of an accepted z."""

    ok: bool
    residuals: Residuals
    reason: str = ""
    tau_a: FloatArray | None = None


def _row_scale(G: FloatArray, z: FloatArray) -> FloatArray:
    scale: FloatArray = np.abs(G).sum(axis=1) * float(np.abs(z).max(initial=0.0))
    return scale


def max_row_violation(C: FloatArray, z: FloatArray, lower: FloatArray,
                      upper: FloatArray) -> float:
    """max_i of the violation of lower_i ≤ c_i z ≤ upper_i over the row's tolerance
    ``min(FEAS_ATOL + FEAS_RTOL · max(|bound_i|, ‖c_i‖₁ ‖z‖∞), FEAS_CAP)``, where |bound_i|
    is the larger finite |lower_i|, |upper_i| (an infinite bound sets no scale).

    Negative when every row holds with room to spare; −inf with no rows; NaN when z, a
    product c_i z or a bound is NaN or not finite where it must be (a NaN never passes
    ``≤ 1``). An equality row a z = b is the row with lower = upper = b.

    A compiled loop ([`qprender.kernels.compiled`][qprender.kernels.compiled]): these are a handful
    of rows, where
    a numpy expression costs more in calls than in arithmetic. ``tests/test_guard.py``
    keeps the numpy expression as the oracle.
    """
    return kernels.max_row_violation(C, z, lower, upper, FEAS_ATOL, FEAS_RTOL, FEAS_CAP)


def all_finite(v: FloatArray) -> bool:
    """Every entry of the vector v finite (a compiled loop: a handful of entries, where
    ``np.isfinite(v).all()`` costs more in calls)."""
    return kernels.all_finite(v)


def within_limit(tau: FloatArray, limit: FloatArray) -> bool:
    """|τ_j| ≤ limit_j + FEAS_ATOL + FEAS_RTOL · limit_j for every actuator (False for NaN)."""
    return all(abs(t) <= lim + FEAS_ATOL + FEAS_RTOL * lim
               for t, lim in zip(tau.tolist(), limit.tolist(), strict=True))


def equality_violation(qp: QP, z: FloatArray) -> float:
    """max_i |A_i z − b_i| / (FEAS_ATOL + FEAS_RTOL·scale_i); ≤ 1 means every row holds."""
    if qp.A.shape[0] == 0:
        return 0.0
    return max_row_violation(qp.A, z, qp.b, qp.b)


def inequality_violation(qp: QP, z: FloatArray) -> float:
    """Largest violation of lower ≤ G z ≤ upper over its tolerance; ≤ 1 means all hold."""
    if qp.G.shape[0] == 0:
        return 0.0
    worst = max_row_violation(qp.G, z, qp.lower, qp.upper)
    return worst if not worst < 0.0 else 0.0  # NaN stays NaN


def refined_optimum(qp: QP, z: FloatArray) -> FloatArray | None:
    """The exact optimum near z, found without the solver's duals.

    A primal active-set method started from z: rows within ``ACTIVE_RTOL`` of a bound at z
    form the first working set (the nearer bound when both are close). Each pass solves the
    KKT system with the working rows as equalities; a row whose multiplier has the wrong
    sign leaves the set, else the most violated row joins it. It ends on a point that
    satisfies every row with every multiplier of the right sign, i.e. a KKT point, which is
    the optimum of the convex QP. ``None`` when none is reached.
    """
    d, p, r = qp.d, qp.A.shape[0], qp.G.shape[0]
    fin_up, fin_lo = np.isfinite(qp.upper), np.isfinite(qp.lower)
    gz = qp.G @ z
    near = ACTIVE_RTOL * np.maximum(1.0, np.maximum(_row_scale(qp.G, z),
                                                    np.abs(np.nan_to_num(gz))))
    slack_up = np.where(fin_up, qp.upper - gz, np.inf)
    slack_lo = np.where(fin_lo, gz - qp.lower, np.inf)
    # working set: +1 upper bound active, -1 lower bound active, 0 free
    side = np.zeros(r, dtype=np.int8)
    side[(slack_up <= near) & (slack_up <= slack_lo)] = 1
    side[(slack_lo <= near) & (slack_lo < slack_up)] = -1
    for _ in range(2 * r + 4):
        idx = np.flatnonzero(side)
        C = np.vstack((qp.A, qp.G[idx]))
        rhs = np.concatenate((qp.b, np.where(side[idx] > 0, qp.upper[idx], qp.lower[idx])))
        k = C.shape[0]
        kkt = np.block([[qp.P, C.T], [C, np.zeros((k, k))]])
        sol = lstsq(kkt, np.concatenate((-qp.q, rhs)), 1e-13)[0]
        zr, nu = sol[:d], sol[d + p:]
        signed = nu * side[idx]  # ≥ 0 for a correctly active row
        scale = max(float(np.max(np.abs(sol[d:]), initial=0.0)), 1e-300)
        if signed.size and float(np.min(signed)) < -1e-9 * scale:
            side[idx[int(np.argmin(signed))]] = 0
            continue
        gzr = qp.G @ zr
        tol = np.minimum(FEAS_ATOL + FEAS_RTOL * np.maximum(
            np.maximum(np.where(fin_up, np.abs(qp.upper), 0.0),
                       np.where(fin_lo, np.abs(qp.lower), 0.0)), _row_scale(qp.G, zr)), FEAS_CAP)
        over = np.where(fin_up, gzr - qp.upper, -np.inf) / tol
        under = np.where(fin_lo, qp.lower - gzr, -np.inf) / tol
        worst = np.maximum(over, under)
        if r == 0 or float(np.max(worst)) <= 1.0:
            probe = QP(qp.P, qp.q, qp.A, qp.b, qp.G, qp.lower, qp.upper)
            return zr if equality_violation(probe, zr) <= 1.0 else None
        j = int(np.argmax(worst))
        side[j] = 1 if over[j] >= under[j] else -1
    return None


def kkt_error(qp: QP, z: FloatArray) -> float:
    """How far z is from satisfying the QP's optimality conditions, from the problem's data
    alone: ≤ 1 certifies z optimal (given that its rows hold, which the guard checks
    first). Shares no code with any backend.

    With g = P z + q and the rows active at z (within the feasibility tolerance), the
    multipliers y are the least-squares fit of g + Aᵀν + G_Sᵀμ = 0; the certificate needs
    the residual within ``KKT_ATOL + KKT_RTOL`` × the size of its terms (|P||z| + |q| +
    |C|ᵀ|y| per component) and every multiplier of an active bound of the right sign
    (μ ≥ 0 at an upper bound, ≤ 0 at a lower one, free where lower = upper). A multiplier
    of the wrong sign drops its row and the fit is made again (its row may be active with
    a zero multiplier), as an active-set method would; the result is the worst ratio.

    A compiled loop ([`qprender.kernels.compiled`][qprender.kernels.compiled]);
    ``tests/test_guard.py`` keeps the
    numpy form as its oracle.
    """
    return kernels.kkt_error(qp.P, qp.q, qp.A, qp.G, qp.lower, qp.upper, z, FEAS_ATOL,
                             FEAS_RTOL, FEAS_CAP, KKT_ATOL, KKT_RTOL)


def optimality_error(qp: QP, z: FloatArray) -> float:
    """Distance from z to the refined optimum over its tolerance (inf when none is found)."""
    zr = refined_optimum(qp, z)
    if zr is None:
        return float("inf")
    tol = OPT_ATOL + OPT_RTOL * float(np.max(np.abs(zr), initial=0.0))
    return float(np.max(np.abs(z - zr), initial=0.0)) / tol


def exact_command(problem: RenderProblem, z: FloatArray,
                  closed_form: Callable[[], ClosedForm]) -> FloatArray | None:
    """The command of the exact optimum (see the module docstring); ``None`` when none is
    found."""
    qp = problem.qp
    cf = closed_form()
    if not qp.has_inequalities:
        return problem.actuator_map(cf.z)
    reduction = reduce_to_actuators(problem, cf)
    if reduction.separable:
        return reduction.clip()
    zr = refined_optimum(qp, z)
    return None if zr is None else problem.actuator_map(zr)


def command_error(problem: RenderProblem, z: FloatArray, tau: FloatArray,
                  closed_form: Callable[[], ClosedForm]) -> float:
    """|τ_a − τ_exact|∞ over ``CMD_ATOL + CMD_RTOL · max(‖τ_exact‖∞, 1)`` (inf when no exact
    optimum is found); ≤ 1 passes."""
    exact = exact_command(problem, z, closed_form)
    if exact is None:
        return float("inf")
    # a handful of actuators: plain floats are cheaper than numpy reductions here
    size = max((abs(v) for v in exact.tolist()), default=0.0)
    error = max((abs(a - b) for a, b in zip(tau.tolist(), exact.tolist(), strict=True)),
                default=0.0)
    if not (math.isfinite(size) and math.isfinite(error)):
        return float("inf")
    return error / (CMD_ATOL + CMD_RTOL * max(size, 1.0))


def check(
    problem: RenderProblem,
    z: FloatArray,
    verify: bool = False,
    closed_form: Callable[[], ClosedForm] | None = None,
    data_checked: bool = False,
    optimal: bool = True,
    certify: bool = False,
) -> GuardVerdict:
    """Accept or reject a decision variable z for ``problem``.

    Checks, in order: problem data finite; z finite; the command τ_a = M z + c finite and
    within the actuator limit; the equality rows; every inequality row; the command against
    the exact optimum's (`command_error()`); with ``verify``, optimality of z itself
    (distance to the closed form for equality-only problems, to the refined active-set
    optimum otherwise). ``data_checked`` skips the first check when the caller has just
    made it. ``closed_form`` is the problem's (cached) closed form. ``optimal=False``
    skips the command check (for the renderer's own fallback, a safe projection that is not
    the optimum when rows couple actuators). ``certify`` checks z's KKT certificate
    (`kkt_error()`) instead: for the closed-form backend, whose answer the command
    check would compare with the very formula that made it.
    """
    qp = problem.qp
    z = np.asarray(z, dtype=np.float64)  # a backend's answer: any dtype it chose
    if not data_checked and not qp.is_finite():
        return GuardVerdict(False, Residuals(np.inf, np.inf), "non-finite problem data")
    if z.shape != (qp.d,) or not all_finite(z):
        return GuardVerdict(False, Residuals(np.inf, np.inf), "non-finite or mis-shaped solution")
    tau = problem.actuator_map(z)
    if not all_finite(tau):
        return GuardVerdict(False, Residuals(np.inf, np.inf), "non-finite actuator command")
    eq = equality_violation(qp, z)
    ineq = inequality_violation(qp, z)
    opt: float | None = None
    if verify:
        if qp.has_inequalities:
            opt = optimality_error(qp, z)
        else:
            cf = (closed_form or problem.closed_form)().z
            tol = OPT_ATOL + OPT_RTOL * float(np.max(np.abs(cf), initial=0.0))
            opt = float(np.max(np.abs(z - cf), initial=0.0)) / tol
    residuals = Residuals(eq, ineq, opt)
    # written so that a NaN residual fails
    if not eq <= 1.0:
        return GuardVerdict(False, residuals, f"underactuation rows violated ({eq:.3g}× tolerance)")
    if not ineq <= 1.0:
        return GuardVerdict(False, residuals, f"inequality rows violated ({ineq:.3g}× tolerance)")
    if problem.actuator_limit is not None and not within_limit(tau, problem.actuator_limit):
        return GuardVerdict(False, residuals, "actuator limit exceeded")
    cmd = command_error(problem, z, tau, closed_form or problem.closed_form) if optimal else 0.0
    if not cmd <= 1.0:
        return GuardVerdict(False, residuals, f"command off the exact optimum's ({cmd:.3g}× "
                       "tolerance)")
    kkt = kkt_error(qp, z) if certify else 0.0
    if not kkt <= 1.0:
        return GuardVerdict(False, residuals, f"no optimality certificate (KKT conditions "
                            f"violated, {kkt:.3g}× tolerance)")
    if opt is not None and not opt <= 1.0:
        return GuardVerdict(False, residuals, f"not optimal ({opt:.3g}× tolerance)")
    return GuardVerdict(True, residuals, tau_a=tau)
