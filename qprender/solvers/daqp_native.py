"""``daqp``: the DAQP dual active-set solver through its own ``Model`` workspace.

Exact on these small dense problems (an active-set method ends on the exact KKT system of
its active set) and the fastest backend here: the recommended default. The workspace is set
up once per problem structure and only the data are updated each step; DAQP starts from the
previous active set.
"""

from __future__ import annotations

from typing import Any

import daqp
import numpy as np

from ..problem import QP
from .base import SOLVE_TIME_LIMIT, Backend, SolverResult, stacked_constraints

#: Settings chosen so that answers agree with the closed form to 1e-9 (see docs/solvers.md).
#: The bounds of a solve (docs/solvers.md): iterations and time.
SETTINGS: dict[str, float] = {"primal_tol": 1e-10, "dual_tol": 1e-12, "iter_limit": 1000,
                              "time_limit": SOLVE_TIME_LIMIT}

_EQUALITY, _INEQUALITY = 5, 0


class DAQPBackend(Backend):
    """Native DAQP with a kept ``daqp.Model``."""

    name = "daqp"
    bounded = True

    def __init__(self, **settings: float) -> None:
        known = set(daqp.Model().settings)  # DAQP itself ignores names it does not know
        unknown = sorted(set(settings) - known)
        if unknown:
            raise ValueError(f"unknown daqp settings {unknown}; daqp has: "
                             f"{', '.join(sorted(known))}")
        self.settings = {**SETTINGS, **settings}
        self.reset()

    def reset(self) -> None:
        self._model: Any = None
        self._key: tuple[int, int, int] | None = None

    def solve_qp(self, qp: QP) -> SolverResult:
        C, lo, up = stacked_constraints(qp)
        key = (qp.d, qp.A.shape[0], qp.G.shape[0])
        if self._model is None or key != self._key:
            sense = np.array([_EQUALITY] * key[1] + [_INEQUALITY] * key[2], dtype=np.intc)
            model = daqp.Model()
            model.settings = self.settings
            flag, _ = model.setup(qp.P, qp.q, C, up, lo, sense)
            if flag < 0:
                self.reset()
                return SolverResult(None, False, None, f"daqp setup failed (exitflag {flag})")
            self._model, self._key = model, key
        else:
            self._model.update(H=qp.P, f=qp.q, A=C, bupper=up, blower=lo)
        x, _, flag, info = self._model.solve()
        iterations = int(info.get("iterations", 0))
        if flag < 0:
            # a failed solve may leave a bad active set behind: start afresh next step
            self.reset()
        return SolverResult(np.array(x, dtype=np.float64), flag == 1, iterations,
                            f"daqp exitflag {flag}")
