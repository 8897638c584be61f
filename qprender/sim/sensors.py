"""Sensor models: Gaussian noise (from :mod:`qprender.sim.noise`), quantisation, range."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..arrays import FloatArray
from ..device_description import LinearSensorFile, PotentiometerFile
from ..linalg import clip


@dataclass(frozen=True)
class SensorModel:
    """reading = clip(resolution · round((value + noise) / resolution), lower, upper).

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

    def measure(self, value: FloatArray, noise: FloatArray | None,
                offset: FloatArray | float = 0.0) -> tuple[FloatArray, bool]:
        """The reading and whether it was clipped to the range. ``noise``: standard normals
        of ``value``'s shape (:class:`~qprender.sim.noise.SensorNoise`), ``None`` when the
        sensor is not :attr:`noisy`; ``offset`` is a sensor bias (what calibration
        removes)."""
        noisy = value + offset + (0.0 + self.noise_std * noise if noise is not None
                                  else 0.0)
        quantised = self.resolution * np.rint(noisy / self.resolution)  # np.round's ufunc
        clipped = clip(quantised, self.lower, self.upper)
        return clipped, bool(np.logical_or.reduce(clipped != quantised, None))
