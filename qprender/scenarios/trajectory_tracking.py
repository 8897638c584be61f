"""Trajectory tracking (Sarac et al. 2018, §IV-C): a sinusoidal desired pose, relaxed user."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from .base import Scenario


class TrajectoryTracking(Scenario):
    """x_d(t) = center + amplitude · sin(2π t / period + phase), ``cycles`` cycles, with a
    relaxed user (γ_u = 0). With one actuator the passive joint fixes the ratio of the
    torques the device can apply, so only some pose combinations can be held: choose the
    target with that in mind (see docs/simulator.md).

    Args:
        center: per joint [rad].
        amplitude: per joint [rad].
        period: [s].
        cycles: number of periods (default 3, as in the paper).
        phase: per joint [rad] (default 0).
    """

    name = "trajectory_tracking"

    def __init__(self, center: ArrayLike, amplitude: ArrayLike, period: float = 4.0,
                 cycles: int = 3, phase: ArrayLike | None = None) -> None:
        self.center = np.asarray(center, dtype=np.float64)
        self.amplitude = np.asarray(amplitude, dtype=np.float64)
        self.phase = np.zeros_like(self.center) if phase is None else np.asarray(
            phase, dtype=np.float64)
        self.period, self.cycles = period, cycles
        self.duration = period * cycles

    def target(self, t: float, x: FloatArray) -> FloatArray:
        return sinusoid(self.center, self.amplitude, self.period, self.phase, t)


def sinusoid(center: ArrayLike, amplitude: ArrayLike, period: ArrayLike, phase: ArrayLike,
             t: float) -> FloatArray:
    """center + amplitude · sin(2π t / period + phase): one trial's (n,) or a batch's
    (B, n) targets (``period`` then (B, 1)) [rad]."""
    out: FloatArray = np.asarray(center) + np.asarray(amplitude) * np.sin(
        2 * np.pi * t / np.asarray(period) + np.asarray(phase))
    return out
