"""What a run's summary reports, accumulated step by step in fixed memory.

A `RunSummary` is a controller listener: it sees every step record once and keeps
sums, never the records, so a run of any length costs the same few hundred bytes.
"""

from __future__ import annotations

import math

import numpy as np

from ..arrays import FloatArray
from .controller import StepRecord
from .listener import Listener


class RunSummary(Listener):
    """Per-joint RMS torque and pose errors, the actuators' delivered energy, device time.

    Attributes:
        steps: records seen.
        rendered: those with a renderer result (the errors are over these).
        energy: Σ force_k · (q_a,k+1 − q_a,k) over consecutive records whose strokes
            are finite [J], as the sum of
            [`delivered_works()`][qprender.control.controller.delivered_works].
        first_t: the first measurement time [s].
        last_t: the last measurement time [s].
    """

    def __init__(self) -> None:
        self.steps = self.rendered = 0
        self.energy = 0.0
        self.first_t = self.last_t = math.nan
        self._torque_err2: FloatArray | None = None
        self._torque_ref2: FloatArray | None = None
        self._pose_err2: FloatArray | None = None
        self._force: FloatArray | None = None
        self._q_a: FloatArray | None = None

    def on_step(self, record: StepRecord) -> None:
        """Count one step (the listener interface)."""
        self.add(record)

    def add(self, record: StepRecord) -> None:
        """Count one step."""
        if self.steps == 0:
            self.first_t = record.t
        self.steps += 1
        self.last_t = record.t
        q_a = record.q_a
        if self._q_a is not None and self._force is not None and np.isfinite(q_a).all() \
                and np.isfinite(self._q_a).all():
            self.energy += float(self._force @ (q_a - self._q_a))
        self._force, self._q_a = record.force.copy(), q_a.copy()
        proxy = record.proxy
        if proxy is None:
            return
        err = proxy.gamma_r - proxy.gamma_d
        pose = record.x - record.x_d
        if self._torque_err2 is None:
            self._torque_err2 = err * err
            self._torque_ref2 = proxy.gamma_d * proxy.gamma_d
            self._pose_err2 = pose * pose
        else:
            assert self._torque_ref2 is not None and self._pose_err2 is not None
            self._torque_err2 += err * err
            self._torque_ref2 += proxy.gamma_d * proxy.gamma_d
            self._pose_err2 += pose * pose
        self.rendered += 1

    def torque_error_ratio(self) -> FloatArray | None:
        """RMS(γ_r − γ_d) / RMS(γ_d) per joint (``None`` before a rendered step)."""
        if self._torque_err2 is None or self._torque_ref2 is None:
            return None
        ratio: FloatArray = np.sqrt(self._torque_err2 / self.rendered) / np.maximum(
            np.sqrt(self._torque_ref2 / self.rendered), 1e-12)
        return ratio

    def torque_error_overall(self) -> float | None:
        """RMS‖γ_r − γ_d‖ / RMS‖γ_d‖ over every joint at once (``None`` before a rendered
        step): the one number to compare runs by, lower is better. A per-joint ratio can
        be large on a joint whose desired torque is small."""
        if self._torque_err2 is None or self._torque_ref2 is None:
            return None
        return float(math.sqrt(float(self._torque_err2.sum()))
                     / max(math.sqrt(float(self._torque_ref2.sum())), 1e-12))

    def pose_error_deg(self) -> FloatArray | None:
        """RMS(x − x_d) per joint [deg] (``None`` before a rendered step)."""
        if self._pose_err2 is None:
            return None
        rms: FloatArray = np.degrees(np.sqrt(self._pose_err2 / self.rendered))
        return rms

    def device_time(self, dt: float) -> float:
        """The device time the run covered [s]: last − first measurement time + one period
        (0 before the first step)."""
        return 0.0 if self.steps == 0 else self.last_t - self.first_t + dt


class ComputeTimes(list[float]):
    """A listener that keeps every step's compute time [s] (for a benchmark's short run;
    a long run uses the runner's fixed-memory statistics)."""

    def __call__(self, record: StepRecord) -> None:
        self.append(record.compute_time)
