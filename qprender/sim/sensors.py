"""Sensor models: Gaussian noise (from [`qprender.sim.noise`][qprender.sim.noise]), quantisation,
range.

A `SensorModel` holds a sensor's parameters; the simulator reads every sensor of a
period in one compiled call
([`qprender.kernels.sensors.read_rows()`][qprender.kernels.sensors.read_rows]), whose numpy form
``tests/test_sim.py`` keeps as the oracle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..device_description import LinearSensorFile, PotentiometerFile


@dataclass(frozen=True)
class SensorModel:
    """reading = clip(resolution · rint((value + offset + noise) / resolution), lower,
    upper), flagged as saturated when the clip changed it.

    Attributes:
        resolution: quantisation step (SI units of the quantity).
        noise_std: standard deviation of the Gaussian noise (same units).
        lower, upper: the measuring range; readings beyond it are clipped and flagged.
    """

    resolution: float
    noise_std: float
    lower: float
    upper: float

    @staticmethod
    def linear(spec: LinearSensorFile) -> SensorModel:
        return SensorModel(spec.resolution, spec.noise_std, spec.range.min, spec.range.max)

    @staticmethod
    def potentiometer(spec: PotentiometerFile) -> SensorModel:
        span = np.radians(spec.span_deg)
        return SensorModel(spec.resolution_rad, float(np.radians(spec.noise_std_deg)),
                           -span / 2, span / 2)

    @property
    def noisy(self) -> bool:
        """Whether a reading takes noise (one standard normal per value)."""
        return bool(self.noise_std)
