"""A closed grasp cycle: close onto a virtual object, hold, open back to the start, rest."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from .virtual_grasp import LIMITS, SQUEEZE, START, VirtualGrasp, touches


class GraspAndRelease(VirtualGrasp):
    """The user closes onto the object, holds, opens back to the start pose and rests:
    a cycle that starts and ends in the same state, over which a passive port returns at
    most the energy it received (the net actuator energy of the run is ≤ 0).

    The object is a wall on each joint, x_d = min(x, x_lim): the torque asked for,
    K_i (x_d − x), is then the gradient of a potential (½ k max(x − x_lim, 0)² per joint),
    so a rendering that delivers net energy over the cycle does so by itself. The
    latched contact of `VirtualGrasp` (the paper's experiment) pulls the joint that
    is short of its limit at contact, and would make every rendering look active.

    Args:
        limits: the object's joint limits [rad].
        start: the user's referent pose at the start and the end [rad].
        squeeze: the referent at the end of the closing ramp [rad].
        closing_time: the closing ramp [s]. hold_time: the squeeze held [s].
        opening_time: the opening ramp back to ``start`` [s].
        rest_time: at the start pose, before and after the cycle [s].
        active_stiffness: the user's active stiffness [N·m/rad].
    """

    name = "grasp_and_release"

    def __init__(self, limits: ArrayLike = LIMITS, start: ArrayLike = START,
                 squeeze: ArrayLike = SQUEEZE, closing_time: float = 2.0,
                 hold_time: float = 1.0, opening_time: float = 2.0,
                 rest_time: float = 0.5, active_stiffness: float = 0.2) -> None:
        super().__init__(limits, start, squeeze, closing_time, active_stiffness,
                         rest_time + closing_time + hold_time + opening_time + rest_time)
        self.hold_time, self.opening_time, self.rest_time = hold_time, opening_time, rest_time

    def referent(self, t: float) -> FloatArray:
        closing = t - self.rest_time
        opening = closing - self.closing_time - self.hold_time
        s = min(max(closing / self.closing_time, 0.0), 1.0)
        s -= min(max(opening / self.opening_time, 0.0), 1.0)
        ref: FloatArray = self.start + s * (self.squeeze - self.start)
        return ref

    def target(self, t: float, x: FloatArray) -> FloatArray:
        if self.contact_time is None and touches(x, self.limits):
            self.contact_time = t
        return walled(x, self.limits)


def walled(x: FloatArray, limits: FloatArray) -> FloatArray:
    """x_d of the wall: min(x, x_lim) (one trial's (n,) or a batch's (B, n))."""
    out: FloatArray = np.minimum(x, limits)
    return out
