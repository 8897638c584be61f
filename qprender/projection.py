"""The rendering QP reduced to the actuator command τ_a, for exact clipping and fallbacks.

For a fixed command τ, the best decision variable is the solution of the equality-constrained
QP  min ½zᵀPz + qᵀz  s.t.  A z = b,  M z + c = τ,  which is affine in τ:

    z(τ) = z₀ + W (τ − τ₀),

where z₀ is the strategy's closed form and τ₀ = M z₀ + c. Along that family the objective is
a quadratic in τ with Hessian H = WᵀPW and minimiser τ₀, and every inequality row becomes a
row on τ. When H is diagonal and every row touches a single actuator (always true for one
actuator; true for a block-diagonal hand of one-actuator fingers with per-actuator
constraints), the QP separates per actuator and clipping τ₀ into its interval is the exact
solution. Otherwise the same reduction gives a feasible, safe fallback by Euclidean
projection of τ₀ onto the rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.linalg import lapack

from .linalg import clip, lstsq
from .problem import ClosedForm, RenderProblem
from .state import FloatArray

#: Relative size below which an off-diagonal Hessian entry or a row coefficient counts as 0.
SEPARABLE_RTOL = 1e-12
#: Tolerance on row bounds when deciding feasibility of a reduced interval.
INTERVAL_TOL = 1e-12


@dataclass(frozen=True)
class ActuatorReduction:
    """The QP of one step written on τ_a (see the module docstring).

    Attributes:
        z0: equality-only closed form.
        tau0: its command M z₀ + c.
        W: ∂z/∂τ along the optimal family, shape (d, m).
        hessian: WᵀPW, shape (m, m).
        rows: inequality rows on τ: lower ≤ R τ ≤ upper.
        exact_map: M W = I, i.e. every τ is reachable along the family.
    """

    z0: FloatArray
    tau0: FloatArray
    W: FloatArray
    hessian: FloatArray
    R: FloatArray
    lower: FloatArray
    upper: FloatArray
    exact_map: bool

    def z_of(self, tau: FloatArray) -> FloatArray:
        """The decision variable that produces command ``tau`` at least cost."""
        return self.z0 + self.W @ (tau - self.tau0)

    @cached_property
    def supports(self) -> tuple[tuple[int, ...], ...]:
        """For each row of R, the actuators it touches: its coefficients above
        SEPARABLE_RTOL of the row's largest (plain floats: a handful of rows and
        actuators)."""
        out = []
        for row in self.R.tolist():
            peak = max((abs(a) for a in row), default=0.0)
            cut = SEPARABLE_RTOL * max(peak, 1e-300)
            out.append(tuple(j for j, a in enumerate(row) if abs(a) > cut))
        return tuple(out)

    @property
    def separable(self) -> bool:
        """True when clipping per actuator is the exact QP solution."""
        m = self.tau0.shape[0]
        if not self.exact_map:
            return False
        if m == 1:
            return True
        H = self.hessian.tolist()  # m×m with m a handful: plain floats
        scale = max(abs(H[i][i]) for i in range(m)) or 1.0
        cut = SEPARABLE_RTOL * scale
        if any(abs(v) > cut or v != v for i, row in enumerate(H) for j, v in enumerate(row)
               if i != j):
            return False
        return all(len(support) <= 1 for support in self.supports)

    def intervals(self) -> tuple[FloatArray, FloatArray, bool]:
        """Per-actuator [lo, hi] from the rows that touch one actuator each.

        Returns lo, hi and whether the rows that touch no actuator hold. Rows touching
        several actuators are ignored here.
        """
        lo, hi, consistent = self._interval_bounds()
        return np.array(lo), np.array(hi), consistent

    def _interval_bounds(self) -> tuple[list[float], list[float], bool]:
        m = self.tau0.shape[0]
        lo, hi = [-math.inf] * m, [math.inf] * m
        consistent = True
        rows = zip(self.supports, self.R.tolist(), self.lower.tolist(), self.upper.tolist(),
                   strict=True)
        for support, row, lb, ub in rows:
            if not support:  # a row on no actuator: 0 must lie within its bounds
                tol = INTERVAL_TOL * max(1.0, abs(lb) if math.isfinite(lb) else 1.0,
                                         abs(ub) if math.isfinite(ub) else 1.0)
                consistent = consistent and lb <= tol and ub >= -tol
            elif len(support) == 1:
                j = support[0]
                a = row[j]
                b1, b2 = (lb / a, ub / a) if a > 0 else (ub / a, lb / a)
                lo[j], hi[j] = max(lo[j], b1), min(hi[j], b2)
        return lo, hi, consistent

    def clip(self) -> FloatArray | None:
        """The exact solution of a separable problem, or ``None`` when infeasible: τ₀
        clipped into each actuator's interval (an interval empty by no more than
        INTERVAL_TOL relative is read as the point lo)."""
        lo, hi, consistent = self._interval_bounds()
        if not consistent:
            return None
        tau = []
        for t, a, b in zip(self.tau0.tolist(), lo, hi, strict=True):
            if a > b + INTERVAL_TOL * max(1.0, abs(b)):
                return None
            b = max(a, b)
            tau.append(min(max(t, a), b))  # τ₀ first: a NaN in it stays NaN
        return np.array(tau)

    def project(self) -> FloatArray | None:
        """A feasible command near τ₀: exact Euclidean projection onto the per-actuator box
        intersected with the rows that touch several actuators, one row at a time (exact for
        a single such row, e.g. the energy tank). ``None`` when no feasible point is found.
        """
        lo, hi, consistent = self.intervals()
        if not consistent or np.any(lo > hi):
            return None
        tau = clip(self.tau0, lo, hi)
        coupled = [i for i, support in enumerate(self.supports) if len(support) > 1]
        for _ in range(20 if len(coupled) > 1 else 1):
            for i in coupled:
                tau = _project_row_in_box(tau, self.R[i], self.lower[i], self.upper[i], lo, hi)
        return tau


def _project_row_in_box(tau: FloatArray, a: FloatArray, lb: float, ub: float,
                        lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Projection of τ onto {lo ≤ τ ≤ hi, lb ≤ aᵀτ ≤ ub}: τ(λ) = clip(τ − λa), bisection on λ."""
    value = float(a @ tau)
    if lb <= value <= ub:
        return tau
    target, sign = (ub, 1.0) if value > ub else (lb, -1.0)

    def excess(lam: float) -> float:
        return sign * (float(a @ clip(tau - sign * lam * a, lo, hi)) - target)

    upper = 1.0
    for _ in range(200):
        if excess(upper) <= 0.0:
            break
        upper *= 2.0
    else:
        return clip(tau - sign * upper * a, lo, hi)
    lower = 0.0
    for _ in range(100):
        mid = 0.5 * (lower + upper)
        if excess(mid) > 0.0:
            lower = mid
        else:
            upper = mid
    return clip(tau - sign * upper * a, lo, hi)


def reduce_to_actuators(problem: RenderProblem, closed: ClosedForm) -> ActuatorReduction:
    """Write the step's QP on the actuator command (see the module docstring)."""
    qp = problem.qp
    M, c = problem.actuator_map
    d, m, p = qp.d, M.shape[0], qp.A.shape[0]
    k = d + p + m
    kkt = np.zeros((k, k))  # [[P, Cᵀ], [C, 0]], C = [A; M], filled in place
    kkt[:d, :d] = qp.P
    kkt[d:d + p, :d] = qp.A
    kkt[d + p:, :d] = M
    kkt[:d, d:] = kkt[d:, :d].T
    rhs = np.zeros((k, m))  # [0; 0; I]
    for j in range(m):
        rhs[d + p + j, j] = 1.0
    _, _, sol, info = lapack.dgesv(kkt, rhs)  # LAPACK directly: a few µs less than numpy's
    if info != 0:  # singular
        sol = lstsq(kkt, rhs)[0]
    W = sol[:d, :]
    z0 = closed.z
    tau0 = M @ z0 + c
    # M W = I to 1e-9 (False for NaN too), on plain floats: an m×m block
    exact = all(abs(v - (i == j)) <= 1e-9 for i, row in enumerate((M @ W).tolist())
                for j, v in enumerate(row))
    R = qp.G @ W
    offset = qp.G @ (z0 - W @ tau0)
    return ActuatorReduction(
        z0=z0, tau0=tau0, W=W, hessian=W.T @ qp.P @ W, R=R,
        lower=qp.lower - offset, upper=qp.upper - offset, exact_map=exact,
    )
