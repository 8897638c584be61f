"""Virtual grasping (Sarac et al. 2018, §IV-B): the finger closes on a virtual object."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..sim.finger import UserSpring, UserTorque
from .base import Scenario

#: The paper's object and closing user, per joint (MCP, PIP) [degrees]: written once here;
#: the runtime classes take their radians, the configuration schemas these values.
LIMITS_DEG = (30.0, 30.0)
START_DEG = (10.0, 10.0)
SQUEEZE_DEG = (42.0, 50.0)


#: the same [rad], the defaults of the runtime classes
LIMITS = tuple(math.radians(v) for v in LIMITS_DEG)
START = tuple(math.radians(v) for v in START_DEG)
SQUEEZE = tuple(math.radians(v) for v in SQUEEZE_DEG)


class VirtualGrasp(Scenario):
    """The object is defined by joint limits x_lim (default 30°, 30°, in radians). x_d = x until any
    joint first reaches its limit, then x_d = x_lim (the contact latches). The simulated user
    closes the finger: its referent pose ramps from ``start`` to ``squeeze`` (beyond the
    limits) over ``closing_time``, with an active stiffness.

    Args:
        limits: the object's joint limits [rad].
        start: referent pose at t = 0 [rad].
        squeeze: referent pose at the end of the closing ramp [rad].
        closing_time: ramp duration [s].
        active_stiffness: the user's active stiffness [N·m/rad].
        duration: length of the run [s].
    """

    name = "virtual_grasp"

    def __init__(self, limits: ArrayLike = LIMITS, start: ArrayLike = START,
                 squeeze: ArrayLike = SQUEEZE, closing_time: float = 2.0,
                 active_stiffness: float = 0.2, duration: float = 3.0) -> None:
        self.limits = np.array(limits, dtype=np.float64)
        self.start = np.array(start, dtype=np.float64)
        self.squeeze = np.array(squeeze, dtype=np.float64)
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
        if self.contact_time is None and touches(x, self.limits):
            self.contact_time = t
        return latched(x, self.limits, self.contact_time is not None)

    def user_torque(self, t: float, x: FloatArray) -> FloatArray:
        torque: FloatArray = self.active_stiffness * (self.referent(t) - x)
        return torque

    def user(self) -> UserTorque:
        """A spring to `referent()` (unless a subclass overrides `user_torque()`)."""
        if type(self).user_torque is VirtualGrasp.user_torque:
            return UserSpring(self.active_stiffness, self.referent)
        return self.user_torque


def touches(x: FloatArray, limits: FloatArray) -> Any:
    """Whether any joint is at or past its limit: one trial's (n,) → bool, a batch's
    (B, n) → (B,)."""
    return np.any(x >= limits, axis=-1)


def latched(x: FloatArray, limits: FloatArray, contact: Any) -> FloatArray:
    """x_d of the latched grasp: the limits once in contact, else the pose itself (one
    trial's (n,) with a bool, or a batch's (B, n) with (B,))."""
    touching = np.asarray(contact)
    out: FloatArray = np.where(touching[..., None] if touching.ndim else touching, limits,
                               x).astype(np.float64)
    return out
