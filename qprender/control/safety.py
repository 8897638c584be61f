"""The safety filter: the last gate before a command reaches the device (docs/safety.md).

Always: the force set-point is finite, within ±max_force, moves at most max_slew·dt per
step, and rises over ``engage_time`` after arming or re-arming (a CHAI3D-style ramp). The
ramp counts control periods from the first sample after arming, so it holds on any clock
origin: simulated time from 0 and ``time.monotonic()`` since boot alike.

Faults and their reactions (each logged with its cause, as `SafetyEvent`):

- non-finite or stale measurement, kinematics failure, non-finite command, an error inside
  the step: hold the last safe command, decaying linearly to zero, for at most
  ``hold_periods`` periods, then the safe state; more than ``max_window_faults`` such
  periods within the last ``fault_window`` periods (an intermittent fault) also means the
  safe state;
- ``max_deadline_misses`` consecutive deadline misses, more than ``max_window_misses``
  misses within the last ``fault_window`` periods, a device fault, a lost link, or a
  listener of the steps that failed (the log could not be written): the safe state at
  once;
- renderer fallback or zero force: pass the (guarded) command on, and log it.

The safe state (zero force, actuators disabled) is latched until `SafetyFilter.rearm()`.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..arrays import FloatArray
from ..errors import ConfigurationError


class Fault(str, enum.Enum):
    """Why the filter stepped in."""

    NON_FINITE_MEASUREMENT = "non_finite_measurement"
    STALE_MEASUREMENT = "stale_measurement"
    KINEMATICS = "kinematics"
    NON_FINITE_COMMAND = "non_finite_command"
    STEP_ERROR = "step_error"
    SOLVER_FALLBACK = "solver_fallback"
    DEADLINE_MISSES = "deadline_misses"
    DEVICE_FAULT = "device_fault"
    LINK_LOST = "link_lost"
    LISTENER_ERROR = "listener_error"


#: Faults that hold the last safe command for a few periods before the safe state.
HOLD_FAULTS = frozenset({Fault.NON_FINITE_MEASUREMENT, Fault.STALE_MEASUREMENT,
                         Fault.KINEMATICS, Fault.NON_FINITE_COMMAND, Fault.STEP_ERROR})
#: Faults that go to the safe state at once.
TRIP_FAULTS = frozenset({Fault.DEADLINE_MISSES, Fault.DEVICE_FAULT, Fault.LINK_LOST,
                         Fault.LISTENER_ERROR})
#: The order in which a cause is named when several faults come together (root causes first).
PRIORITY = (Fault.LINK_LOST, Fault.DEVICE_FAULT, Fault.LISTENER_ERROR, Fault.DEADLINE_MISSES,
            Fault.NON_FINITE_MEASUREMENT, Fault.STALE_MEASUREMENT, Fault.KINEMATICS,
            Fault.STEP_ERROR, Fault.NON_FINITE_COMMAND, Fault.SOLVER_FALLBACK)


def _cause(faults: frozenset[Fault]) -> Fault:
    return next(f for f in PRIORITY if f in faults)


class SafetyMode(str, enum.Enum):
    ARMED = "armed"  #: normal operation
    HOLDING = "holding"  #: holding the last safe command while a fault lasts
    SAFE = "safe"  #: zero force, disabled, latched


@dataclass(frozen=True)
class SafetyEvent:
    """A logged reaction: at time ``t`` [s] (the measurement's), ``fault`` led to
    ``action``; ``host_t`` is the host's monotonic clock [s] when known, ``detail`` says
    more (an error's message)."""

    t: float
    fault: Fault
    action: str
    host_t: float | None = None
    detail: str = ""


def _finite_positive(name: str, value: float) -> None:
    if not (np.isfinite(value) and value > 0):
        raise ConfigurationError(f"safety.{name}", f"must be finite and > 0 (got {value!r})")


@dataclass(frozen=True)
class SafetyLimits:
    """See docs/safety.md. Forces in N (or N·m), times in s, counts in control periods.

    Attributes:
        max_force: the largest force set-point [N].
        max_slew: the fastest change of the set-point [N/s].
        engage_time: the ramp from zero after arming [s].
        hold_periods: periods a hold fault may last before the safe state.
        max_deadline_misses: consecutive missed deadlines that trip the safe state.
        stale_after: a measurement older than this at the write is stale [s].
        fault_window: the window of the intermittent-fault counts [periods].
        max_window_faults: periods with a hold fault allowed within the window.
        max_window_misses: missed deadlines allowed within the window.
    """

    max_force: float
    max_slew: float = 5000.0
    engage_time: float = 0.2
    hold_periods: int = 5
    max_deadline_misses: int = 5
    stale_after: float = 0.005
    fault_window: int = 1000
    max_window_faults: int = 100
    max_window_misses: int = 200

    def __post_init__(self) -> None:
        for name in ("max_force", "max_slew", "stale_after"):
            _finite_positive(name, getattr(self, name))
        if not (np.isfinite(self.engage_time) and self.engage_time >= 0):
            raise ConfigurationError("safety.engage_time", "must be finite and ≥ 0 s "
                                     f"(got {self.engage_time!r})")
        if self.hold_periods < 0:
            raise ConfigurationError("safety.hold_periods", f"must be ≥ 0 (got "
                                     f"{self.hold_periods})")
        for name in ("max_deadline_misses", "fault_window", "max_window_faults",
                     "max_window_misses"):
            if getattr(self, name) < 1:
                raise ConfigurationError(f"safety.{name}", f"must be ≥ 1 (got "
                                         f"{getattr(self, name)})")


@dataclass(frozen=True)
class FilterOutput:
    """The command to send: force set-point per actuator, whether actuators are on, the
    filter's mode, and every fault seen this step (the caller's and the filter's own)."""

    force: FloatArray
    enable: bool
    mode: SafetyMode
    faults: frozenset[Fault] = frozenset()


class WindowCount:
    """A running sum over the last ``size`` periods (a ring buffer, nothing allocated per
    period)."""

    def __init__(self, size: int) -> None:
        self._counts = np.zeros(size, dtype=np.int64)
        self._i = 0
        self.total = 0

    def push(self, count: int) -> int:
        """Record this period's count; returns the sum over the window."""
        self.total += count - int(self._counts[self._i])
        self._counts[self._i] = count
        self._i = (self._i + 1) % self._counts.size
        return self.total

    def clear(self) -> None:
        self._counts[:] = 0
        self.total = 0


class SafetyFilter:
    """See the module docstring.

    Args:
        limits: the limits.
        m: number of actuators.
        dt: control period [s].
    """

    def __init__(self, limits: SafetyLimits, m: int, dt: float) -> None:
        _finite_positive("dt", dt)
        self.limits, self.m, self.dt = limits, m, dt
        #: every reaction so far, in order
        self.events: list[SafetyEvent] = []
        self._subscribers: list[Callable[[SafetyEvent], None]] = []
        self._faults = WindowCount(limits.fault_window)
        self._misses = WindowCount(limits.fault_window)
        self._consecutive = 0
        from ..kernels.safety import safety_rows  # compiled (or loaded) here, not in a period

        self._rows = safety_rows
        self._flag = np.zeros(1, dtype=np.int64)  # the armed step's row flag (held before)
        self.rearm()

    def subscribe(self, callback: Callable[[SafetyEvent], None]) -> None:
        """Call ``callback`` with every `SafetyEvent` from now on, as it is logged
        (a controller pushes them to its listeners)."""
        self._subscribers.append(callback)

    def rearm(self) -> None:
        """Leave the safe state: forces ramp up again from zero, from the next sample on
        (whatever its clock reads), and the fault windows start empty."""
        self.mode = SafetyMode.ARMED
        self._last = np.zeros(self.m)
        self._armed_periods = 0
        self._held = 0
        self._consecutive = 0
        self._faults.clear()
        self._misses.clear()

    @property
    def ramp(self) -> float:
        """The engage ramp's factor for the next armed period, in [0, 1]."""
        lim = self.limits
        if lim.engage_time == 0:
            return 1.0
        return min(1.0, self._armed_periods * self.dt / lim.engage_time)

    def _log(self, t: float, fault: Fault, action: str, host_t: float | None,
             detail: str) -> None:
        event = SafetyEvent(t, fault, action, host_t, detail)
        self.events.append(event)
        for callback in self._subscribers:
            callback(event)

    def _safe(self, t: float, faults: frozenset[Fault], action: str, host_t: float | None,
              detail: str) -> FilterOutput:
        if self.mode is not SafetyMode.SAFE:
            self._log(t, _cause(faults), action, host_t, detail)
        self.mode = SafetyMode.SAFE
        self._last = np.zeros(self.m)
        return FilterOutput(np.zeros(self.m), False, SafetyMode.SAFE, faults)

    def _deadline_trip(self, missed: int) -> bool:
        self._consecutive = self._consecutive + missed if missed > 0 else 0
        in_window = self._misses.push(missed)
        lim = self.limits
        return self._consecutive >= lim.max_deadline_misses or in_window > lim.max_window_misses

    def filter(self, t: float, desired: ArrayLike, faults: frozenset[Fault] = frozenset(),
               missed: int = 0, host_t: float | None = None, detail: str = ""
               ) -> FilterOutput:
        """The safe command for this step.

        Args:
            t: the measurement's time [s] (for the log).
            desired: the renderer's force per actuator [N].
            faults: the faults the caller saw this step.
            missed: deadlines missed just before this step (the real-time runner's count).
            host_t: the host's monotonic clock [s], logged with any event.
            detail: more about the faults (an error's message), logged with any event.
        """
        if self._deadline_trip(missed):
            faults = faults | {Fault.DEADLINE_MISSES}
        if self.mode is SafetyMode.SAFE:
            return FilterOutput(np.zeros(self.m), False, SafetyMode.SAFE, faults)
        trip = faults & TRIP_FAULTS
        if trip:
            return self._safe(t, trip, "safe state: zero force, disabled", host_t, detail)
        force = np.asarray(desired, dtype=np.float64).reshape(-1)
        bad = force.shape != (self.m,) or not np.isfinite(force).all()
        if bad and not faults & HOLD_FAULTS:  # no upstream cause explains it
            faults = faults | {Fault.NON_FINITE_COMMAND}
        hold = faults & HOLD_FAULTS
        for f in sorted(faults - HOLD_FAULTS - TRIP_FAULTS):
            self._log(t, f, "passed the guarded command on", host_t, detail)
        lim = self.limits
        if self._faults.push(1 if hold else 0) > lim.max_window_faults:
            return self._safe(t, hold or faults, f"more than {lim.max_window_faults} faulty "
                              f"periods in {lim.fault_window}, safe state", host_t, detail)
        if hold:
            self._held += 1
            if self._held > lim.hold_periods:
                return self._safe(t, hold, f"held {lim.hold_periods} periods, then safe state",
                                  host_t, detail)
            if self.mode is SafetyMode.ARMED:
                self._log(t, _cause(hold), "holding the last command, decaying to zero",
                          host_t, detail)
            self.mode = SafetyMode.HOLDING
            # linear decay: zero by the period the safe state would come
            self._last = self._last * (1.0 - 1.0 / (lim.hold_periods + 2 - self._held))
            return FilterOutput(self._last.copy(), True, SafetyMode.HOLDING, faults)
        self._held = 0
        self.mode = SafetyMode.ARMED
        out = np.empty((1, self.m))
        self.armed_rows(force.reshape(1, self.m), self._last.reshape(1, self.m), out,
                        self._flag)  # self._last moves to out[0] in place
        return FilterOutput(out[0], True, SafetyMode.ARMED, faults)

    def armed_rows(self, desired: FloatArray, last: FloatArray, out: FloatArray,
                   flags: NDArray[np.int64]) -> None:
        """The armed path for rows of set-points (B, m): each clipped to ±max_force,
        times the engage ramp, moved at most max_slew·dt from its row of ``last`` (updated
        in place), clipped again, into ``out``; a non-finite one sets its row's flag
        (`filter()` holds before it gets here). This filter's own row is B = 1; the study's
        batch engine passes its B trials (one ramp: they were armed together). One call of
        the compiled [`safety_rows()`][qprender.kernels.safety.safety_rows]; the ramp
        advances by one period."""
        lim = self.limits
        ramp = self.ramp
        self._armed_periods += 1
        self._rows(desired, last, ramp, lim.max_force, lim.max_slew * self.dt, out, flags)
