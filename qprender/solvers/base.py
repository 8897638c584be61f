"""The backend interface: one object per renderer, keeping its workspace between steps."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..arrays import FloatArray
from ..problem import QP, RenderProblem


@dataclass(frozen=True)
class SolverResult:
    """A backend's raw answer. ``found`` is the solver's own claim and is never trusted.

    Attributes:
        z: the returned decision variable (``None`` when the solver gave nothing).
        found: the solver reported success.
        iterations: iteration count where the backend reports it.
        message: solver status text.
    """

    z: FloatArray | None
    found: bool
    iterations: int | None = None
    message: str = ""


#: Every solve that can run the device loop is bounded: a time limit of its own [s] (the
#: loop then misses deadlines and trips the safe state; the device's watchdog never starves
#: on a solver that does not return) where the solver has one, and an iteration limit.
SOLVE_TIME_LIMIT = 0.05


class Backend(ABC):
    """A QP solver behind one name. Instances are stateful (workspace, warm start)."""

    #: The registry name.
    name: ClassVar[str]
    #: Every solve stops within an iteration (and, where it can, a time) limit, so the
    #: backend may run in the device loop ([`loop_solvers()`][qprender.solvers.loop_solvers]).
    bounded: ClassVar[bool] = False

    def solve(self, problem: RenderProblem) -> SolverResult:
        """Solve one step's problem. May raise for bad data; the renderer catches that."""
        return self.solve_qp(problem.qp)

    @abstractmethod
    def solve_qp(self, qp: QP) -> SolverResult:
        """Solve a bare QP (used for rendering and for K_st regularisation)."""

    def reset(self) -> None:  # noqa: B027
        """Drop the kept workspace and warm-start data (default: nothing kept)."""


def stacked_constraints(qp: QP) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Equality and inequality rows as one two-sided block: l ≤ [A; G] z ≤ u."""
    C = np.vstack((qp.A, qp.G))
    return C, np.concatenate((qp.b, qp.lower)), np.concatenate((qp.b, qp.upper))



