"""The host-side force loop of the paper: PI on the actuator force error, for devices that
take a PWM duty (a geared, non-backdrivable actuator whose stroke speed follows the duty).

    v = K_P e + K_I ∫e dt,   e = τ_d − τ_sensed,   duty = clip(v / v_max, −1, 1)

The output is a stroke-speed command v [m/s] (so K_P is in m/s per N and K_I in m/s² per N,
as in docs/simulator.md), turned into a duty by the actuator's top speed. Anti-windup by
conditional integration: the integral stops growing while the output is saturated in the
direction of the error.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..errors import ConfigurationError
from ..linalg import clip


class ForceLoop:
    """PI force loop with anti-windup and output limits.

    Args:
        kp: proportional gain [m/s per N], ≥ 0.
        ki: integral gain [m/s² per N], ≥ 0.
        max_speed: the actuator's top stroke speed [m/s]: duty 1 means this speed.
        m: number of actuators.
    """

    def __init__(self, kp: float, ki: float, max_speed: float, m: int = 1) -> None:
        for name, v in (("kp", kp), ("ki", ki)):
            if not (math.isfinite(v) and v >= 0):
                raise ConfigurationError(f"force_loop.{name}",
                                         f"must be finite and ≥ 0 (got {v!r})", v)
        if not (math.isfinite(max_speed) and max_speed > 0):
            raise ConfigurationError("max_speed", f"must be > 0 m/s (got {max_speed!r})",
                                     max_speed)
        self.kp, self.ki, self.max_speed = float(kp), float(ki), float(max_speed)
        self._integral = np.zeros(m)

    @property
    def integral(self) -> FloatArray:
        """∫e dt per actuator [N·s]."""
        integral: FloatArray = self._integral.copy()
        return integral

    def reset(self) -> None:
        """Forget the integral (on engage, re-arm or a fault)."""
        self._integral[:] = 0.0

    def update(self, tau_desired: ArrayLike, tau_sensed: ArrayLike, dt: float) -> FloatArray:
        """One loop step: the PWM duty in [−1, 1] per actuator."""
        e = np.asarray(tau_desired, dtype=np.float64) - np.asarray(tau_sensed, dtype=np.float64)
        if not np.isfinite(e).all():
            return np.zeros_like(self._integral)
        trial = self._integral + e * dt
        v = self.kp * e + self.ki * trial
        saturated = np.abs(v) > self.max_speed
        winding = saturated & (np.sign(v) == np.sign(e))
        self._integral = np.where(winding, self._integral, trial)
        v = self.kp * e + self.ki * self._integral
        duty: FloatArray = clip(v / self.max_speed, -1.0, 1.0)
        return duty
