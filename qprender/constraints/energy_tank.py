"""An energy tank: the device never delivers more energy than it has stored."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..errors import ConfigurationError
from ..problem import InequalityRows
from ..state import RenderState
from ..validation import broadcast, positive_parameter
from .base import Constraint, RowContext
from .observer import PassivityObserver, increment_bounds


class EnergyTank(Constraint):
    r"""Passivity by energy budget, booked from position increments.

    Each step, before the QP is built, the tank books the energy of the command that acted
    over the last period from the measured stroke increment (`.observer`),
    ΔE = τ_prevᵀ Δq_a: a positive ΔE (the device did work on the finger) drains the tank,
    a negative one (the user did work on the device) refills it, and the level is capped
    at ``capacity``. The step's rows then bound the **worst-case** energy of the new
    command over the next period, over every increment within δ (``margin``) of the
    prediction d, by an equal share of the budget B = max(E − E_min, 0) per actuator:

    $$
    \tau_i (d_i \pm \delta_i) \le B / m, \qquad \tau_a = M z + c.
    $$

    Without a prediction (``window = 0``, the default) d = 0 and the rows are a force
    limit that scales with the level, |τ_i| ≤ B / (m δ_i), with δ the largest stroke per
    period: the device then never delivers more than it has stored while the stroke moves
    at most δ per period, whatever the sensor noise, and an empty tank gives no force. With
    a trend over ``window`` periods, forces that oppose a trusted motion are free; δ must
    then bound the trend's lag too (`.observer`). τ_a = 0 is always feasible, and the
    rows are a box on each τ_i, so the closed form's exact clip applies. Needs
    ``RenderState.qdot_a`` and ``RenderState.dt``.

    Args:
        capacity: the largest energy the tank holds [J], > 0.
        initial: the level at start [J], in [0, capacity]; default ``capacity``.
        minimum: the level below which no energy is delivered [J], in [0, capacity).
        margin: δ per actuator [m or rad per period], > 0: the bound on the next
            increment's distance from the prediction; without a prediction, the rated
            stroke speed times the period (``qprender.app.config`` uses the device's).
        window: N, the periods of the motion trend; 0 (default) for no prediction.
    """

    name = "energy_tank"

    def __init__(self, capacity: float, initial: float | None = None,
                 minimum: float = 0.0, *, margin: ArrayLike, window: int = 0) -> None:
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
        self.margin = positive_parameter(margin, "margin")
        self.observer = PassivityObserver(window)
        self.reset()

    def reset(self) -> None:
        """Refill to ``initial`` and clear the energy counters."""
        self.energy = self.initial
        self.observer.reset()

    @property
    def delivered(self) -> float:
        """Energy the device delivered to the finger so far [J]."""
        return self.observer.delivered

    @property
    def absorbed(self) -> float:
        """Energy the finger put into the device so far [J]."""
        return self.observer.absorbed

    def observe(self, state: RenderState, tau_prev: FloatArray) -> None:
        """Book the energy of the previous command: drain, refill, cap."""
        self.energy = min(self.capacity, self.energy - self.observer.book(state, tau_prev))

    @property
    def budget(self) -> float:
        """Energy the next command may deliver [J]: max(E − E_min, 0)."""
        return max(self.energy - self.minimum, 0.0)

    def bounds(self, m: int) -> tuple[FloatArray, FloatArray]:
        """The box on τ_a that this step's rows state: the worst-case energy of the next
        step, over the motion trend the observer has booked, within B / m."""
        d, delta = self.observer.trend(m, broadcast(self.margin, m, "margin"))
        return increment_bounds(d, delta, np.full(m, self.budget / m))

    def rows(self, ctx: RowContext) -> InequalityRows:
        lo, hi = self.bounds(ctx.state.m)
        return InequalityRows.on_map(ctx.actuator_map, lo, hi)

    def __repr__(self) -> str:
        return (f"EnergyTank(capacity={self.capacity:g}, initial={self.initial:g}, "
                f"minimum={self.minimum:g}, margin={self.margin.tolist()}, "
                f"window={self.observer.window})")
