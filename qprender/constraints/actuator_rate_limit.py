"""Actuator rate limit: the command moves at most max_step per control step."""

from __future__ import annotations

from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..linalg import clip
from ..problem import InequalityRows
from ..validation import broadcast, positive_parameter
from .base import Constraint, RowContext


class ActuatorRateLimit(Constraint):
    """τ_prev − max_step ≤ τ_a ≤ τ_prev + max_step.

    τ_prev is the command the renderer emitted on the previous step; it starts at zero, so
    forces also ramp up from zero after construction or `Renderer.reset()`.

    Args:
        max_step: largest change per step and actuator [N or N·m], > 0.
    """

    name = "actuator_rate_limit"

    def __init__(self, max_step: ArrayLike) -> None:
        self.max_step = positive_parameter(max_step, "max_step")

    def rows(self, ctx: RowContext) -> InequalityRows:
        step = broadcast(self.max_step, ctx.state.m, "max_step")
        return InequalityRows.on_map(ctx.actuator_map, ctx.tau_prev - step, ctx.tau_prev + step)

    def toward_zero(self, tau_prev: FloatArray) -> FloatArray:
        """Zero force, reached at most ``max_step`` per step: a renderer that cannot trust
        any answer still honours the rate limit on its way to zero."""
        step = broadcast(self.max_step, tau_prev.size, "max_step")
        out: FloatArray = clip(0.0, tau_prev - step, tau_prev + step)
        return out

    def __repr__(self) -> str:
        return f"ActuatorRateLimit(max_step={self.max_step.tolist()})"
