"""``closed-form``: the strategy's own formula, exact; exact clipping where it applies."""

from __future__ import annotations

from ..errors import UnsupportedProblem
from ..problem import QP, RenderProblem
from ..projection import reduce_to_actuators
from .base import Backend, SolverResult

#: Solvers suggested when the closed form cannot handle coupled inequality rows.
QP_SUGGESTIONS = ("daqp", "osqp", "clarabel")


class ClosedFormBackend(Backend):
    """Equality-only problems: the strategy's closed form (eq. 5, 10, 13).

    With inequality rows, the exact solution when the problem separates per actuator (one
    actuator, or a block-diagonal hand of one-actuator fingers with per-actuator rows): the
    closed form clipped into each actuator's feasible interval (see
    [`qprender.projection`][qprender.projection]). Coupled rows raise `UnsupportedProblem` naming
    the
    QP solvers that handle them.
    """

    name = "closed-form"
    bounded = True

    def solve(self, problem: RenderProblem) -> SolverResult:
        closed = problem.closed_form()
        if not problem.qp.has_inequalities:
            return SolverResult(closed.z, True, None, "closed form")
        reduction = reduce_to_actuators(problem, closed)
        if not reduction.separable:
            raise UnsupportedProblem(
                self.name,
                "the inequality rows couple several actuators (or the objective does), so "
                "clipping per actuator is not exact",
                QP_SUGGESTIONS,
            )
        tau = reduction.clip()
        if tau is None:
            return SolverResult(None, False, None, "infeasible: empty actuator interval")
        return SolverResult(reduction.z_of(tau), True, None, "closed form, clipped")

    def solve_qp(self, qp: QP) -> SolverResult:
        """A bare QP has no strategy closed form: use a QP solver for it."""
        raise UnsupportedProblem(self.name, "a bare QP has no closed form", QP_SUGGESTIONS)
