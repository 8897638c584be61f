"""A passivity controller: the dissipation that brings the observed port energy back."""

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


class PassivityController(Constraint):
    r"""The time-domain passivity controller of Hannaford and Ryu (2002), as QP rows.

    The passivity observer (`.observer`) books, from position increments, the energy
    the port has taken in, E = initial + absorbed − delivered (no cap); a passive port
    never has E < 0.

    - While E ≥ 0 the rows keep it so at the worst case, as an uncapped
      [`EnergyTank`][qprender.EnergyTank] does: |τ_i| ≤ E / (m δ_i), with δ (``margin``) the
      largest stroke per period.
    - When E < 0 (the stroke moved more than δ in a period, or the sensor's noise was
      booked) the controller takes over: each actuator gets the variable damping that
      returns its share D = −E/m against the motion trend d (the mean increment over
      ``window`` periods), trusted only beyond its margin δ_t (``trend_margin``):

    $$
    \tau_i = -\operatorname{sign}(d_i)\,
    \min\left(\frac{D}{|d_i| - \delta_{t,i}},\;
    b\,\frac{|d_i| - \delta_{t,i}}{dt},\; \text{limit}_i\right),
    and τ_i = 0 while |d_i| ≤ δ_t,i. The first term returns D within one period, the
    second caps the damping at b (``damping``) so that the force fades with the motion
    (the trend lags it by about N/2 periods), the third keeps the actuator within its
    saturation. The strategy's own command is not used until E ≥ 0 again: a lagging
    trend under a free "opposing" force was measured to pump energy (docs/theory.md).
    $$

    Any strategy's command goes through these rows (τ_a = M z + c), so the controller
    wraps every strategy alike. Needs ``RenderState.qdot_a`` and ``RenderState.dt``.

    Args:
        margin: δ per actuator [m or rad per period], > 0: the largest stroke per period
            (the rated speed times the period).
        limit: the largest dissipating force per actuator [N], > 0 (the saturation limit).
        damping: b, the largest variable damping [N·s/m], > 0.
        trend_margin: δ_t per actuator [m or rad per period], > 0: the bound on the next
            increment's distance from the trend (sensor noise and the trend's lag).
        initial: the energy the port may deliver before it has absorbed any [J], ≥ 0.
        window: N, the periods of the motion trend, ≥ 1 (default 20).
    """

    name = "passivity_controller"

    def __init__(self, margin: ArrayLike, limit: ArrayLike, damping: float, *,
                 trend_margin: ArrayLike, initial: float = 0.0, window: int = 20) -> None:
        self.margin = positive_parameter(margin, "margin")
        self.limit = positive_parameter(limit, "limit")
        self.damping = float(positive_parameter(damping, "damping")[0])
        self.trend_margin = positive_parameter(trend_margin, "trend_margin")
        init = float(initial)
        if not np.isfinite(init) or init < 0.0:
            raise ConfigurationError("initial", f"must be finite and ≥ 0 J (got {initial!r})",
                                     initial)
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ConfigurationError("window", f"must be an integer ≥ 1 (got {window!r})",
                                     window)
        self.initial = init
        self.observer = PassivityObserver(window)

    def reset(self) -> None:
        """Forget the observed energy."""
        self.observer.reset()

    @property
    def energy(self) -> float:
        """The observed port energy E = initial − (delivered − absorbed) [J]."""
        return self.initial - self.observer.net

    def observe(self, state: RenderState, tau_prev: FloatArray) -> None:
        """Book the energy of the command that acted over the last period."""
        self.observer.book(state, tau_prev)

    def bounds(self, m: int, dt: float) -> tuple[FloatArray, FloatArray]:
        """The box on τ_a that this step's rows state (period ``dt`` [s])."""
        energy = self.energy
        if energy >= 0.0:  # never below 0 at the worst case: |τ_i| ≤ E / (m δ_max)
            return increment_bounds(np.zeros(m), broadcast(self.margin, m, "margin"),
                                    np.full(m, energy / m))
        d, delta = self.observer.trend(m, broadcast(self.trend_margin, m, "trend_margin"))
        trusted = np.abs(d) - delta
        with np.errstate(divide="ignore", invalid="ignore"):
            force = np.minimum(np.minimum(-energy / m / trusted, self.damping * trusted / dt),
                               broadcast(self.limit, m, "limit"))
        force = np.where(trusted > 0.0, -np.sign(d) * force, 0.0)
        return force, force.copy()

    def rows(self, ctx: RowContext) -> InequalityRows:
        dt = ctx.state.dt
        if dt is None:
            raise ConfigurationError("state", "PassivityController needs RenderState(dt=...)")
        lo, hi = self.bounds(ctx.state.m, dt)
        return InequalityRows.on_map(ctx.actuator_map, lo, hi)

    def __repr__(self) -> str:
        return (f"PassivityController(margin={self.margin.tolist()}, "
                f"limit={self.limit.tolist()}, damping={self.damping:g}, "
                f"trend_margin={self.trend_margin.tolist()}, initial={self.initial:g}, "
                f"window={self.observer.window})")
