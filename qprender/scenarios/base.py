"""A scenario: the target the renderer chases and, in simulation, what the user does."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from ..arrays import FloatArray
from ..sim.finger import RELAXED, UserTorque


class Scenario(ABC):
    """A target pose x_d(t, x) and a simulated user's torque γ_u(t, x).

    Attributes:
        name: used in configs and logs.
        duration: the scenario's natural length [s].
    """

    name: str = ""
    duration: float = 0.0

    @abstractmethod
    def target(self, t: float, x: FloatArray) -> FloatArray:
        """The desired pose x_d [rad] at time t [s], given the measured pose x [rad]."""

    def user_torque(self, t: float, x: FloatArray) -> FloatArray:
        """The simulated user's own torque [N·m] (default: a relaxed user, 0)."""
        return np.zeros_like(x)

    def user(self) -> UserTorque:
        """The simulated user as the simulator takes it: a [`UserSpring`][qprender.sim.UserSpring]
        where `user_torque()` is one (the simulator then steps whole periods
        compiled), else `user_torque()` itself. A subclass that overrides
        `user_torque()` gets the method back."""
        if type(self).user_torque is Scenario.user_torque:
            return RELAXED
        return self.user_torque

    def reset(self) -> None:  # noqa: B027
        """Forget any state (e.g. a latched contact) before a new run."""
