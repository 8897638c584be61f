"""The passivity observer and the energy rows that the tank and the passivity controller
share (Hannaford and Ryu, "Time-domain passivity control of haptic interfaces", IEEE
Transactions on Robotics and Automation 18(1), 2002).

The energy through the device port is observed from **position increments**, never from a
differentiated velocity: over step k the actuators delivered

$$
\\Delta E_k = \\tau_{k-1}^T (q_{a,k} - q_{a,k-1}),
$$

the command that acted over the period times the stroke it moved. Sensor noise enters once
(the increment's), instead of being amplified by 1/dt as in a velocity, and with a force
that changes slowly the noise of successive increments cancels (Σ τ (n_k − n_{k−1})
telescopes), so the observed energy does not drift the way an integrated noisy velocity
does.

The next increment is not known when the next command is chosen. What the rows trust is a
prediction d of it and a bound δ on the prediction's error, |Δq_{k+1} − d| ≤ δ. Without a
prediction (``window = 0``), d = 0 and δ is the largest stroke per period, which the
actuator's rated speed bounds. With one, d is the mean increment over the last N periods
(the noise of two readings divided by N) and δ must cover that noise **and** the change of
the motion over the window, which lags it by about N/2 periods. The worst-case energy of a
command τ_i over the next step is τ_i d_i + δ_i |τ_i| (`increment_bounds()`).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ..arrays import FloatArray
from ..errors import ConfigurationError
from ..state import RenderState

#: bounds smaller than this [N or N·m] are taken as 0
FORCE_FLOOR = 1e-9


class PassivityObserver:
    """The energy the actuators delivered through the port, from position increments.

    Args:
        window: N, the periods over which the motion trend is taken; 0 (the default) for
            no trend (`trend()` then predicts no motion).

    Attributes:
        delivered: energy the device put into the finger so far [J], ≥ 0.
        absorbed: energy the finger put into the device so far [J], ≥ 0.
        steps: the steps booked.
    """

    def __init__(self, window: int = 0) -> None:
        if isinstance(window, bool) or not isinstance(window, int) or window < 0:
            raise ConfigurationError("window", f"must be an integer ≥ 0 (got {window!r})",
                                     window)
        self.window = window
        self.reset()

    def reset(self) -> None:
        """Forget the history."""
        self.delivered = 0.0
        self.absorbed = 0.0
        self.steps = 0
        self._recent: deque[FloatArray] = deque(maxlen=max(self.window, 1))
        self._sum: FloatArray | None = None

    @property
    def net(self) -> float:
        """delivered − absorbed [J]: > 0 when the device has generated energy."""
        return self.delivered - self.absorbed

    def book(self, state: RenderState, tau_applied: FloatArray) -> float:
        """Book the last period: ΔE = τ_appliedᵀ Δq_a (`increment()`). Returns ΔE [J]."""
        step = increment(state)
        delta = float(tau_applied @ step)
        if delta >= 0.0:
            self.delivered += delta
        else:
            self.absorbed -= delta
        self.steps += 1
        if self.window:
            self._remember(step)
        return delta

    def _remember(self, step: FloatArray) -> None:
        if self._sum is None or self._sum.shape != step.shape:
            self._recent.clear()
            self._sum = np.zeros_like(step)
        if len(self._recent) == self.window:
            self._sum -= self._recent[0]
        self._recent.append(step)
        self._sum += step
        if self.steps % self.window == 0:  # no round-off drift of the running sum
            self._sum = np.sum(self._recent, axis=0)

    def trend(self, m: int, margin: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(d, δ): the predicted next increment and the bound on its error.

        Without a window: (0, margin). With one: the mean increment over the window, and
        the margin widened by N / (increments booked) while the window fills (nothing
        booked yet: d = 0, δ = ∞)."""
        if not self.window:
            return np.zeros(m), margin
        count = len(self._recent)
        if self._sum is None or self._sum.shape != (m,) or count == 0:
            return np.zeros(m), np.full(m, np.inf)
        return self._sum / count, margin * (self.window / count)


def increment(state: RenderState) -> FloatArray:
    """The measured stroke increment of the last period, Δq_a = q̇_a · dt.

    The controller forms q̇_a as that increment divided by the period, so the product is
    the increment itself: no derivative enters the energy.

    Raises:
        ConfigurationError: the state has no ``qdot_a`` or ``dt``.
    """
    if state.qdot_a is None or state.dt is None:
        raise ConfigurationError(
            "state", "the passivity observer needs RenderState(qdot_a=..., dt=...) every step")
    out: FloatArray = state.qdot_a * state.dt
    return out


def increment_bounds(d: FloatArray, delta: FloatArray,
                     budget: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The interval [lo, hi] of each τ_i whose worst-case energy over the next step,
    max over |Δq − d_i| ≤ δ_i of τ_i Δq, is at most ``budget_i`` ≥ 0.

    Each bound is one of the rows τ_i (d_i ± δ_i) ≤ b_i solved for τ_i; the interval
    always holds 0. With d_i = 0 it is |τ_i| ≤ b_i / δ_i. A bound within
    `FORCE_FLOOR` of 0 is 0.

    Args:
        d: the predicted increment per actuator. delta: δ > 0 per actuator (may be ∞).
        budget: b ≥ 0 per actuator [J].
    """
    lo = np.full(d.shape, -np.inf)
    hi = np.full(d.shape, np.inf)
    for a in (d + delta, d - delta):
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(np.isinf(a), 0.0, budget / a)
        hi = np.where(a > 0.0, np.minimum(hi, ratio), hi)
        lo = np.where(a < 0.0, np.maximum(lo, ratio), lo)
    # a box narrower than any actuator resolves is zero (solvers stall on a 1e-11 N box)
    return np.where(lo > -FORCE_FLOOR, 0.0, lo), np.where(hi < FORCE_FLOOR, 0.0, hi)


def rated_margin(max_speed: float, dt: float) -> float:
    """δ without a prediction: the largest stroke per period at the rated speed [m]."""
    return max_speed * dt


def sensor_margin(resolution: float, noise_std: float, window: int,
                  sigmas: float = 3.0) -> float:
    """The sensor's part of δ for a trend over ``window`` periods: ``sigmas`` standard
    deviations of two readings N periods apart (each with Gaussian noise σ and
    quantisation r, variance σ² + r²/12), divided by N [m per period]. The change of the
    motion over the window is not in it: add it."""
    return sigmas * float(np.sqrt(2.0 * (noise_std ** 2 + resolution ** 2 / 12.0))) / window
