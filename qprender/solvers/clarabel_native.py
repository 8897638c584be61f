"""``clarabel``: the Clarabel interior-point solver with its workspace kept.

Data updates need presolve off and structural zeros kept. Interior-point methods do not
warm-start, so only the setup is saved. The tolerances below, and what Clarabel's defaults
and its NaN handling were measured to do, are in docs/solvers.md ("Settings and
why").
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import clarabel
import numpy as np

from ..problem import QP
from .base import SOLVE_TIME_LIMIT, Backend, SolverResult
from .sparse_pattern import DensePattern, UpperPattern

#: Settings chosen so that answers agree with the closed form to 1e-7 (see docs/solvers.md).
SETTINGS: dict[str, Any] = {
    "verbose": False,
    "presolve_enable": False,
    "input_sparse_dropzeros": False,
    "tol_gap_abs": 1e-13,
    "tol_gap_rel": 1e-13,
    "tol_feas": 1e-13,
    "tol_ktratio": 1e-11,
    "static_regularization_constant": 1e-10,
    "iterative_refinement_reltol": 1e-15,
    "iterative_refinement_abstol": 1e-15,
    "iterative_refinement_max_iter": 30,
    "max_iter": 100,  # the bounds of a solve (docs/solvers.md)
    "time_limit": SOLVE_TIME_LIMIT,
}


class ClarabelBackend(Backend):
    """Native Clarabel with a kept solver object and data updates."""

    name = "clarabel"
    bounded = True

    def __init__(self, **settings: Any) -> None:
        self.settings = {**SETTINGS, **settings}
        self.reset()

    def reset(self) -> None:
        self._solver: Any = None
        self._key: tuple[object, ...] | None = None

    def solve_qp(self, qp: QP) -> SolverResult:
        fixed = np.isfinite(qp.lower) & (qp.lower == qp.upper)
        if fixed.any():  # a zero-width box has no interior: an equality (the zero cone)
            free = ~fixed
            qp = replace(qp, A=np.vstack((qp.A, qp.G[fixed])),
                         b=np.concatenate((qp.b, qp.lower[fixed])), G=qp.G[free],
                         lower=qp.lower[free], upper=qp.upper[free])
        G, h, pattern = qp.one_sided()
        p = qp.A.shape[0]
        C = np.vstack((qp.A, G))
        rhs = np.concatenate((qp.b, h))
        key = (qp.d, p, pattern)
        if self._solver is None or key != self._key:
            self._P, self._C = UpperPattern(qp.d), DensePattern(*C.shape)
            cones: list[Any] = []
            if p:
                cones.append(clarabel.ZeroConeT(p))
            if G.shape[0]:
                cones.append(clarabel.NonnegativeConeT(G.shape[0]))
            settings = clarabel.DefaultSettings()
            for name, value in self.settings.items():
                setattr(settings, name, value)
            self._solver = clarabel.DefaultSolver(self._P.matrix(qp.P), qp.q,
                                                  self._C.matrix(C), rhs, cones, settings)
            self._key = key
        else:
            self._solver.update(P=self._P.values(qp.P), q=qp.q, A=self._C.values(C), b=rhs)
        sol = self._solver.solve()
        found = sol.status == clarabel.SolverStatus.Solved
        return SolverResult(np.array(sol.x, dtype=np.float64), bool(found), int(sol.iterations),
                            f"clarabel {sol.status}")
