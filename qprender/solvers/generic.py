"""Any solver ``qpsolvers`` knows, called the way most users call it (``solve_problem``).

This path converts the problem on every call and keeps no workspace; it is here for reach
(proxqp, quadprog, piqp, ... without code of ours) and, as ``qpsolvers:NAME``, to compare
against the native backends. The previous answer is passed as ``initvals`` (warm start where
the solver takes one). Unconstrained QPs get a vacuous row so that the named solver, not
qpsolvers' LSQR substitute, answers them. Tolerances are tightened for the solvers we know
(below; docs/solvers.md has what each was measured to return at its defaults, and the
output guard rejects a wrong answer that reports success).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import qpsolvers

from ..arrays import FloatArray
from ..problem import QP
from .base import SOLVE_TIME_LIMIT, Backend, SolverResult

#: Per-solver settings that make answers agree with the closed form to 1e-7.
TIGHT_SETTINGS: dict[str, dict[str, Any]] = {
    "osqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": False},
    "clarabel": {"tol_gap_abs": 1e-13, "tol_gap_rel": 1e-13, "tol_feas": 1e-13,
                 "tol_ktratio": 1e-11, "static_regularization_constant": 1e-10,
                 "iterative_refinement_reltol": 1e-15, "iterative_refinement_abstol": 1e-15,
                 "iterative_refinement_max_iter": 30},
    "proxqp": {"eps_abs": 1e-10, "eps_rel": 0.0},
    "piqp": {"eps_abs": 1e-12, "eps_rel": 1e-12, "eps_duality_gap_abs": 1e-12,
             "eps_duality_gap_rel": 1e-12},
    "daqp": {"primal_tol": 1e-10},
    "quadprog": {},
}

#: The bounds qprender sets on each solve (docs/solvers.md): iterations, and time where the
#: solver has a limit of its own. A solver missing here cannot be bounded, and cannot run
#: the device loop (it still runs in ``qprender bench`` and through the API).
BOUNDS: dict[str, dict[str, Any]] = {
    "osqp": {"max_iter": 20000, "time_limit": SOLVE_TIME_LIMIT},
    "clarabel": {"max_iter": 100, "time_limit": SOLVE_TIME_LIMIT},
    "daqp": {"iter_limit": 1000, "time_limit": SOLVE_TIME_LIMIT},
    # outer iterations; a fuzzed, badly scaled QP took 20 s unbounded, 1.6 s at 1000 and
    # 13 ms at 100 here (tests/test_solvers.py)
    "proxqp": {"max_iter": 100},
    "piqp": {"max_iter": 250},
}



class GenericBackend(Backend):
    """``qpsolvers.solve_problem`` with the named solver; no kept workspace."""

    name = "qpsolvers"

    def __init__(self, solver: str, **settings: Any) -> None:
        self.solver = solver
        self.settings = {**TIGHT_SETTINGS.get(solver, {}), **BOUNDS.get(solver, {}),
                         **settings}
        self.reset()

    def reset(self) -> None:
        self._previous: FloatArray | None = None

    def solve_qp(self, qp: QP) -> SolverResult:
        generic = qp.to_qpsolvers(copy=False)  # with a vacuous row when it has none
        initvals = self._previous if self._previous is not None and \
            self._previous.shape == (qp.d,) else None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            solution = qpsolvers.solve_problem(generic, solver=self.solver, initvals=initvals,
                                               **self.settings)
        z = None if solution.x is None else np.array(solution.x, dtype=np.float64)
        if solution.found and z is not None and np.all(np.isfinite(z)):
            self._previous = z
        else:
            self._previous = None
        info = solution.extras.get("info") if isinstance(solution.extras, dict) else None
        iterations = getattr(info, "iter_ext", getattr(info, "iter", None))
        return SolverResult(z, bool(solution.found),
                            None if iterations is None else int(iterations),
                            f"qpsolvers:{self.solver}")
