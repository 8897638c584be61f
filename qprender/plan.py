"""The renderer's plan: the buffers every step's QP is written into, allocated once.

A `RenderPlan` is the data half of a model/data split (Pinocchio's, or OSQP's kept
workspace): the [`Renderer`][qprender.Renderer] holds the model (strategy, constraints,
solver); the plan holds, for one problem shape (n joints, m actuators, d variables, p
underactuation rows, r inequality rows), one flat float64 buffer whose slices are the QP's
seven arrays, and a [`QP`][qprender.problem.QP] made once over those slices. Each step
writes its values into the buffer (`RenderPlan.load()`); the backend receives the same
arrays every step, so a kept workspace only takes new values.

Because the data P, q, A, b, G lie in one contiguous slice, the QP's finiteness check
reduces it once instead of once per array ([`is_finite()`][qprender.problem.QP.is_finite]).

``Renderer.build`` loads a fresh plan (its arrays belong to the problem it returns);
``Renderer.step`` loads the kept one, so a step's problem is only valid until the next step.
"""

from __future__ import annotations

import numpy as np

from . import kernels
from .arrays import FloatArray
from .problem import Equality, InequalityRows, Objective, packed_qp

#: (n, m, d, p, r): joints, actuators, decision variables, equality rows, inequality rows.
PlanKey = tuple[int, int, int, int, int]


class RenderPlan:
    """Preallocated QP arrays for one problem shape (see the module docstring).

    Args:
        key: (n, m, d, p, r).
        actuator_limit: the tightest per-actuator |τ_a| bound of the renderer's
            constraints, or ``None`` (read once when the plan is made).
    """

    __slots__ = ("actuator_limit", "key", "qp")

    def __init__(self, key: PlanKey, actuator_limit: FloatArray | None) -> None:
        _, _, d, p, r = key
        sizes = (d * d, d, p * d, p, r * d, r, r)
        ends = np.cumsum(sizes).tolist()
        buffer = np.zeros(ends[-1])
        starts = [0, *ends[:-1]]
        P, q, A, b, G, lower, upper = (buffer[s:e] for s, e in zip(starts, ends, strict=True))
        data_end = ends[4]  # P, q, A, b, G: the entries that must be finite
        self.key = key
        self.qp = packed_qp(buffer[:data_end], P.reshape(d, d), q, A.reshape(p, d), b,
                            G.reshape(r, d), lower, upper)
        self.actuator_limit = actuator_limit

    @staticmethod
    def key_of(n: int, m: int, objective: Objective, equality: Equality,
               rows: InequalityRows) -> PlanKey:
        """The shape of one step's problem."""
        return (n, m, objective.q.shape[0], equality.A.shape[0], rows.G.shape[0])

    def load(self, objective: Objective, equality: Equality, rows: InequalityRows) -> bool:
        """Write one step's objective, underactuation rows (scaled to unit norm, as
        [`normalized_rows()`][qprender.problem.normalized_rows] does, by the same kernel) and
        inequality
        rows into the buffers. Returns whether an underactuation row vanished."""
        qp = self.qp
        qp.P[...] = objective.P
        qp.q[...] = objective.q
        deficient = False
        if qp.A.shape[0]:
            deficient = kernels.normalize_rows(equality.A, equality.b, qp.A, qp.b)
        if rows.G.shape[0]:
            qp.G[...] = rows.G
            qp.lower[...] = rows.lower
            qp.upper[...] = rows.upper
        return deficient
