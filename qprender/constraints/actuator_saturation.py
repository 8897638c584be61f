"""Actuator saturation: |τ_a| ≤ limit per actuator."""

from __future__ import annotations

from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..problem import InequalityRows
from ..validation import Broadcasts, positive_parameter
from .base import Constraint, RowContext


class ActuatorSaturation(Constraint):
    """−limit ≤ τ_a ≤ limit, with τ_a = M z + c.

    Args:
        limit: the largest force per actuator [N, or N·m for a rotary actuator], > 0; a
            scalar applies to every actuator.
    """

    name = "actuator_saturation"

    def __init__(self, limit: ArrayLike) -> None:
        self._limit = positive_parameter(limit, "limit")
        self._limit.setflags(write=False)
        self._per_m = Broadcasts(self._limit, "limit")

    @property
    def limit(self) -> FloatArray:
        """The limit as given (read-only): one entry, or one per actuator."""
        return self._limit

    def actuator_limit(self, m: int) -> FloatArray:
        """The limit of each of m actuators, made once per m (read-only)."""
        return self._per_m(m)

    def rows(self, ctx: RowContext) -> InequalityRows:
        lim = self.actuator_limit(ctx.state.m)
        return InequalityRows.on_map(ctx.actuator_map, -lim, lim)

    def __repr__(self) -> str:
        return f"ActuatorSaturation(limit={self.limit.tolist()})"
