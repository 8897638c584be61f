"""``osqp``: OSQP (ADMM) through its native API with the workspace kept between steps.

The workspace is set up once per structure (full dense sparsity patterns, so that any entry
may change), the data are updated each step, and the iterates of the previous step
warm-start the next. Tolerances are tight, polishing and adaptive rho are off;
docs/solvers.md ("Settings and why") gives the measurements behind each.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import osqp

from ..problem import QP
from .base import SOLVE_TIME_LIMIT, Backend, SolverResult, stacked_constraints
from .sparse_pattern import DensePattern, UpperPattern

#: Settings chosen so that answers agree with the closed form to 1e-7 (see docs/solvers.md).
SETTINGS: dict[str, Any] = {
    "eps_abs": 1e-10,
    "eps_rel": 1e-10,
    "polishing": False,
    "polish_refine_iter": 5,
    "max_iter": 20000,  # the bounds of a solve (docs/solvers.md)
    "time_limit": SOLVE_TIME_LIMIT,
    "warm_starting": True,
    "adaptive_rho": False,
    "verbose": False,
}


class OSQPBackend(Backend):
    """Native OSQP with a kept workspace, data updates and warm start."""

    name = "osqp"
    bounded = True

    def __init__(self, **settings: Any) -> None:
        self.settings = {**SETTINGS, **settings}
        self.reset()

    def reset(self) -> None:
        self._solver: Any = None
        self._key: tuple[int, int] | None = None

    def solve_qp(self, qp: QP) -> SolverResult:
        C, lo, up = stacked_constraints(qp)
        key = (qp.d, C.shape[0])
        if self._solver is None or key != self._key:
            self._P, self._C = UpperPattern(qp.d), DensePattern(*C.shape)
            solver = osqp.OSQP()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                solver.setup(self._P.matrix(qp.P), qp.q, self._C.matrix(C), lo, up,
                             **self.settings)
            self._solver, self._key = solver, key
        else:
            self._solver.update(q=qp.q, l=lo, u=up, Px=self._P.values(qp.P),
                                Ax=self._C.values(C))
        result = self._solver.solve(raise_error=False)
        info = result.info
        found = info.status_val == osqp.SolverStatus.OSQP_SOLVED
        if not found:
            self.reset()
        return SolverResult(np.array(result.x, dtype=np.float64), bool(found), int(info.iter),
                            f"osqp {info.status}")
