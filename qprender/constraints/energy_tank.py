"""An energy tank: the device never delivers more energy than it has stored."""

from __future__ import annotations

import numpy as np

from ..errors import ConfigurationError
from ..problem import InequalityRows
from ..state import FloatArray, RenderState
from .base import Constraint, RowContext


class EnergyTank(Constraint):
    """Passivity by energy budget.

    Each step, before the QP is built, the tank books the energy of the previous command
    over the last period, ΔE = τ_prevᵀ q̇_a · dt: a positive ΔE (the device did work on the
    finger) drains the tank, a negative one (the user did work on the device) refills it,
    and the level is capped at ``capacity``. The step's row then bounds the energy the new
    command would deliver at the measured velocity:

    .. math::

        \\dot q_a^T (M z + c)\\, dt \\le \\max(E - E_{min}, 0).

    The right-hand side is never negative, so τ_a = 0 is always feasible.
    Needs ``RenderState.qdot_a`` and ``RenderState.dt``.

    Args:
        capacity: the largest energy the tank holds [J], > 0.
        initial: the level at start [J], in [0, capacity]; default ``capacity``.
        minimum: the level below which no energy is delivered [J], in [0, capacity).
    """

    name = "energy_tank"

    def __init__(self, capacity: float, initial: float | None = None,
                 minimum: float = 0.0) -> None:
        cap = float(capacity)
        if not np.isfinite(cap) or cap <= 0.0:
            raise ConfigurationError("capacity", f"must be finite and > 0 J (got {capacity!r})",
                                     capacity)
        init = cap if initial is None else float(initial)
        if not np.isfinite(init) or not 0.0 <= init <= cap:
            raise ConfigurationError("initial", f"must be in [0, capacity={cap}] J "
                                     f"(got {initial!r})", initial)
        emin = float(minimum)
        if not np.isfinite(emin) or not 0.0 <= emin < cap:
            raise ConfigurationError("minimum", f"must be in [0, capacity={cap}) J "
                                     f"(got {minimum!r})", minimum)
        self.capacity, self.initial, self.minimum = cap, init, emin
        self.reset()

    def reset(self) -> None:
        """Refill to ``initial`` and clear the energy counters."""
        self.energy = self.initial
        self.delivered = 0.0
        self.absorbed = 0.0

    @staticmethod
    def _velocity(state: RenderState) -> tuple[FloatArray, float]:
        if state.qdot_a is None or state.dt is None:
            raise ConfigurationError(
                "state", "EnergyTank needs RenderState(qdot_a=..., dt=...) every step")
        return state.qdot_a, state.dt

    def observe(self, state: RenderState, tau_prev: FloatArray) -> None:
        """Book the energy of the previous command: drain, refill, cap."""
        qdot, dt = self._velocity(state)
        delta = float(tau_prev @ qdot) * dt
        if delta >= 0.0:
            self.delivered += delta
            self.energy -= delta
        else:
            self.absorbed -= delta
            self.energy = min(self.capacity, self.energy - delta)

    @property
    def budget(self) -> float:
        """Energy the next command may deliver [J]: max(E − E_min, 0)."""
        return max(self.energy - self.minimum, 0.0)

    def rows(self, ctx: RowContext) -> InequalityRows:
        qdot, dt = self._velocity(ctx.state)
        row = (qdot * dt)[None, :]
        M, c = ctx.actuator_map
        return InequalityRows(row @ M, np.array([-np.inf]), np.array([self.budget]) - row @ c)

    def __repr__(self) -> str:
        return (f"EnergyTank(capacity={self.capacity:g}, initial={self.initial:g}, "
                f"minimum={self.minimum:g})")
