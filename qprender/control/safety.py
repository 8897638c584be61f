"""The safety filter: the last gate before a command reaches the device (DESIGN §7).

Always: the force set-point is finite, within ±max_force, moves at most max_slew·dt per
step, and rises over ``engage_time`` after engaging or re-arming (a CHAI3D-style ramp).

Faults and their reactions (each logged with its cause, as :class:`SafetyEvent`):

- non-finite or stale measurement, kinematics failure, non-finite command: hold the last
  safe command for at most ``hold_periods`` periods, then the safe state;
- ``max_deadline_misses`` consecutive deadline misses, or a device fault: the safe state at
  once;
- renderer fallback or zero force: pass the (guarded) command on, and log it.

The safe state (zero force, actuators disabled) is latched until :meth:`SafetyFilter.rearm`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ConfigurationError
from ..state import FloatArray


class Fault(str, enum.Enum):
    """Why the filter stepped in."""

    NON_FINITE_MEASUREMENT = "non_finite_measurement"
    STALE_MEASUREMENT = "stale_measurement"
    KINEMATICS = "kinematics"
    NON_FINITE_COMMAND = "non_finite_command"
    SOLVER_FALLBACK = "solver_fallback"
    DEADLINE_MISSES = "deadline_misses"
    DEVICE_FAULT = "device_fault"


#: Faults that hold the last safe command for a few periods before the safe state.
HOLD_FAULTS = frozenset({Fault.NON_FINITE_MEASUREMENT, Fault.STALE_MEASUREMENT,
                         Fault.KINEMATICS, Fault.NON_FINITE_COMMAND})
#: Faults that go to the safe state at once.
TRIP_FAULTS = frozenset({Fault.DEADLINE_MISSES, Fault.DEVICE_FAULT})
#: The order in which a cause is named when several faults come together (root causes first).
PRIORITY = (Fault.DEVICE_FAULT, Fault.DEADLINE_MISSES, Fault.NON_FINITE_MEASUREMENT,
            Fault.STALE_MEASUREMENT, Fault.KINEMATICS, Fault.NON_FINITE_COMMAND,
            Fault.SOLVER_FALLBACK)


def _cause(faults: frozenset[Fault]) -> Fault:
    return next(f for f in PRIORITY if f in faults)


class Mode(str, enum.Enum):
    ARMED = "armed"  #: normal operation
    HOLDING = "holding"  #: holding the last safe command while a fault lasts
    SAFE = "safe"  #: zero force, disabled, latched


@dataclass(frozen=True)
class SafetyEvent:
    """A logged reaction: at time ``t`` [s], ``fault`` led to ``action``."""

    t: float
    fault: Fault
    action: str


@dataclass(frozen=True)
class SafetyLimits:
    """See docs/safety.md. Forces in N (or N·m), times in s."""

    max_force: float
    max_slew: float = 5000.0
    engage_time: float = 0.2
    hold_periods: int = 5
    max_deadline_misses: int = 5
    stale_after: float = 0.005

    def __post_init__(self) -> None:
        for name in ("max_force", "max_slew", "stale_after"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigurationError(f"safety.{name}", f"must be finite and > 0 (got {v!r})")
        if not (np.isfinite(self.engage_time) and self.engage_time >= 0):
            raise ConfigurationError("safety.engage_time", "must be ≥ 0 s")
        if self.hold_periods < 0 or self.max_deadline_misses < 1:
            raise ConfigurationError("safety.hold_periods", "hold_periods ≥ 0 and "
                                     "max_deadline_misses ≥ 1")


@dataclass(frozen=True)
class FilterOutput:
    """The command to send: force set-point per actuator, and whether actuators are on."""

    force: FloatArray
    enable: bool
    mode: Mode


class SafetyFilter:
    """See the module docstring.

    Args:
        limits: the limits.
        m: number of actuators.
        dt: control period [s].
    """

    def __init__(self, limits: SafetyLimits, m: int, dt: float) -> None:
        self.limits, self.m, self.dt = limits, m, dt
        self.events: list[SafetyEvent] = []
        self.rearm(0.0)

    def rearm(self, t: float) -> None:
        """Leave the safe state: forces ramp up again from zero."""
        self.mode = Mode.ARMED
        self._last = np.zeros(self.m)
        self._engaged_at = t
        self._held = 0

    def _safe(self, t: float, fault: Fault | None, action: str) -> FilterOutput:
        if self.mode is not Mode.SAFE and fault is not None:
            self.events.append(SafetyEvent(t, fault, action))
        self.mode = Mode.SAFE
        self._last = np.zeros(self.m)
        return FilterOutput(np.zeros(self.m), False, Mode.SAFE)

    def filter(self, t: float, desired: ArrayLike, faults: frozenset[Fault] = frozenset()
               ) -> FilterOutput:
        """The safe command for this step, given the renderer's force and the faults seen."""
        if self.mode is Mode.SAFE:
            return FilterOutput(np.zeros(self.m), False, Mode.SAFE)
        trip = faults & TRIP_FAULTS
        if trip:
            return self._safe(t, _cause(trip), "safe state: zero force, disabled")
        force = np.asarray(desired, dtype=np.float64).reshape(-1)
        bad = force.shape != (self.m,) or not np.isfinite(force).all()
        if bad and not faults & HOLD_FAULTS:  # no upstream cause explains it
            faults = faults | {Fault.NON_FINITE_COMMAND}
        hold = faults & HOLD_FAULTS
        for f in sorted(faults - HOLD_FAULTS - TRIP_FAULTS):
            self.events.append(SafetyEvent(t, f, "passed the guarded command on"))
        if hold:
            self._held += 1
            if self._held > self.limits.hold_periods:
                return self._safe(t, _cause(hold),
                                  f"held {self.limits.hold_periods} periods, then safe state")
            if self.mode is Mode.ARMED:
                self.events.append(SafetyEvent(t, _cause(hold), "holding the last command"))
            self.mode = Mode.HOLDING
            return FilterOutput(self._last.copy(), True, Mode.HOLDING)
        self._held = 0
        self.mode = Mode.ARMED
        lim = self.limits
        ramp = 1.0 if lim.engage_time == 0 else min(1.0, max(0.0, (t - self._engaged_at)
                                                               / lim.engage_time))
        target = np.clip(force, -lim.max_force, lim.max_force) * ramp
        step = lim.max_slew * self.dt
        out = np.clip(target, self._last - step, self._last + step)
        out = np.clip(out, -lim.max_force, lim.max_force)
        self._last = out
        return FilterOutput(out.copy(), True, Mode.ARMED)
