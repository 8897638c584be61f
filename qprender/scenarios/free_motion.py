"""Free motion: x_d = x, the device should be transparent."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..sim.finger import UserSpring, UserTorque
from .base import Scenario


class FreeMotion(Scenario):
    """x_d = x, while the (simulated) user moves the finger along a sinusoidal referent pose
    with an active stiffness: γ_u = K_active (x_ref(t) − x).

    Args:
        center: middle of the user's motion [rad].
        amplitude: half range of the user's motion per joint [rad].
        period: period of the motion [s].
        active_stiffness: the user's active stiffness [N·m/rad] (up to ~10× passive).
        duration: length of the run [s].
    """

    name = "free_motion"

    def __init__(self, center: ArrayLike, amplitude: ArrayLike, period: float = 2.0,
                 active_stiffness: float = 0.2, duration: float = 4.0) -> None:
        self.center = np.asarray(center, dtype=np.float64)
        self.amplitude = np.asarray(amplitude, dtype=np.float64)
        self.period, self.active_stiffness, self.duration = period, active_stiffness, duration

    def referent(self, t: float) -> FloatArray:
        """The pose the user steers toward [rad]."""
        ref: FloatArray = self.center + self.amplitude * np.sin(2 * np.pi * t / self.period)
        return ref

    def target(self, t: float, x: FloatArray) -> FloatArray:
        return np.array(x, dtype=np.float64)

    def user_torque(self, t: float, x: FloatArray) -> FloatArray:
        torque: FloatArray = self.active_stiffness * (self.referent(t) - x)
        return torque

    def user(self) -> UserTorque:
        """A spring to `referent()` (unless a subclass overrides `user_torque()`)."""
        if type(self).user_torque is FreeMotion.user_torque:
            return UserSpring(self.active_stiffness, self.referent)
        return self.user_torque
