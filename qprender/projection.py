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

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from . import kernels
from .arrays import FloatArray
from .linalg import clip, lstsq
from .problem import ClosedForm, RenderProblem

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
    def _bounds(self) -> tuple[FloatArray, FloatArray, bool, NDArray[np.int64]]:
        """The per-actuator intervals, whether the rows on no actuator hold, and how many
        actuators each row touches ([`qprender.kernels.intervals()`][qprender.kernels.intervals],
        compiled)."""
        return kernels.intervals(self.R, self.lower, self.upper, SEPARABLE_RTOL,
                                 INTERVAL_TOL)

    @property
    def row_actuators(self) -> NDArray[np.int64]:
        """For each row of R, how many actuators it touches: its coefficients above
        SEPARABLE_RTOL of the row's largest."""
        return self._bounds[3]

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
        return bool(np.all(self.row_actuators <= 1))

    def intervals(self) -> tuple[FloatArray, FloatArray, bool]:
        """Per-actuator [lo, hi] from the rows that touch one actuator each.

        Returns lo, hi and whether the rows that touch no actuator hold. Rows touching
        several actuators are ignored here.
        """
        lo, hi, consistent, _ = self._bounds
        return lo.copy(), hi.copy(), consistent

    def clip(self) -> FloatArray | None:
        """The exact solution of a separable problem, or ``None`` when infeasible: τ₀
        clipped into each actuator's interval (an interval empty by no more than
        INTERVAL_TOL relative is read as the point lo)."""
        lo, hi, consistent, _ = self._bounds
        if not consistent:
            return None
        return kernels.clip(self.tau0, lo, hi, INTERVAL_TOL)

    def project(self) -> FloatArray | None:
        """A feasible command near τ₀: exact Euclidean projection onto the per-actuator box
        intersected with the rows that touch several actuators, one row at a time (exact for
        a single such row, e.g. the energy tank). ``None`` when no feasible point is found.
        """
        lo, hi, consistent = self.intervals()
        if not consistent or np.any(lo > hi):
            return None
        tau = clip(self.tau0, lo, hi)
        coupled = np.flatnonzero(self.row_actuators > 1).tolist()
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
    """Write the step's QP on the actuator command (see the module docstring).

    W solves the KKT system [[P, Cᵀ], [C, 0]] W' = [0; 0; I], C = [A; M]: by a compiled
    elimination
    ([`qprender.kernels.compiled.kkt_solution()`][qprender.kernels.compiled.kkt_solution]), or by
    minimum-norm least
    squares when that matrix is singular; the products then are one compiled kernel
    ([`qprender.kernels.compiled.reduction()`][qprender.kernels.compiled.reduction]).
    ``tests/test_projection.py`` keeps the
    numpy form as the oracle.
    """
    qp = problem.qp
    M, c = problem.actuator_map
    z0 = closed.z
    W = kernels.kkt_solution(qp.P, qp.A, M)
    if W is None:  # singular: the minimum-norm solution
        d, m, p = qp.d, M.shape[0], qp.A.shape[0]
        C = np.vstack((qp.A, M))
        kkt = np.block([[qp.P, C.T], [C, np.zeros((p + m, p + m))]])
        rhs = np.vstack((np.zeros((d + p, m)), np.eye(m)))
        W = lstsq(kkt, rhs)[0][:d, :]
    tau0, hessian, R, lower, upper, exact = kernels.reduction(qp.P, M, c, qp.G, qp.lower,
                                                              qp.upper, z0, W)
    return ActuatorReduction(z0=z0, tau0=tau0, W=W, hessian=hessian, R=R, lower=lower,
                             upper=upper, exact_map=exact)
