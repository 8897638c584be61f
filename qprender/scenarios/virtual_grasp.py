"""Virtual grasping (Sarac et al. 2018, §IV-B): the finger closes on a virtual object."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..state import FloatArray
from .base import Scenario


class VirtualGrasp(Scenario):
    """The object is defined by joint limits x_lim (default 30°, 30°). x_d = x until any
    joint first reaches its limit, then x_d = x_lim (the contact latches). The simulated user
    closes the finger: its referent pose ramps from ``start`` to ``squeeze`` (beyond the
    limits) over ``closing_time``, with an active stiffness.

    Args:
        limits_deg: the object's joint limits [degrees].
        start_deg: referent pose at t = 0 [degrees].
        squeeze_deg: referent pose at the end of the closing ramp [degrees].
        closing_time: ramp duration [s].
        active_stiffness: the user's active stiffness [N·m/rad].
        duration: length of the run [s].
    """

    name = "virtual_grasp"

    def __init__(self, limits_deg: ArrayLike = (30.0, 30.0),
                 start_deg: ArrayLike = (10.0, 10.0), squeeze_deg: ArrayLike = (42.0, 50.0),
                 closing_time: float = 2.0, active_stiffness: float = 0.2,
                 duration: float = 3.0) -> None:
        self.limits = np.radians(np.asarray(limits_deg, dtype=np.float64))
        self.start = np.radians(np.asarray(start_deg, dtype=np.float64))
        self.squeeze = np.radians(np.asarray(squeeze_deg, dtype=np.float64))
        self.closing_time, self.active_stiffness = closing_time, active_stiffness
        self.duration = duration
        self.contact_time: float | None = None

    def reset(self) -> None:
        self.contact_time = None

    def referent(self, t: float) -> FloatArray:
        s = min(max(t / self.closing_time, 0.0), 1.0)
        ref: FloatArray = self.start + s * (self.squeeze - self.start)
        return ref

    def target(self, t: float, x: FloatArray) -> FloatArray:
        if self.contact_time is None and np.any(x >= self.limits):
            self.contact_time = t
        if self.contact_time is None:
            return np.array(x, dtype=np.float64)
        limits: FloatArray = self.limits.copy()
        return limits

    def user_torque(self, t: float, x: FloatArray) -> FloatArray:
        torque: FloatArray = self.active_stiffness * (self.referent(t) - x)
        return torque
