"""The device interface every backend implements (simulator, CAN exoskeleton, ...).

Shaped like python-can's ``BusABC``: ``read()`` returns what the sensors give, ``write()``
sends one command, ``close()`` is idempotent, and a device is a context manager. A run
configuration names its device by kind (``device.kind``): the kind's schema, from
`qprender.app.schemas.DEVICES`, opens the backend
([`qprender.app.schemas.devices`][qprender.app.schemas.devices]).
"""

from __future__ import annotations

import enum
import logging
import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType

import numpy as np

from .arrays import FloatArray
from .errors import ConfigurationError
from .errors import DeviceError as DeviceError  # defined in the one hierarchy, used here
from .kinematics import Kinematics

log = logging.getLogger(__name__)


class DeviceStatus(enum.IntFlag):
    """Status flags of a `Measurement` (bits; ``OK`` is none set)."""

    OK = 0
    SENSOR_SATURATED = 1  #: a sensor reading was clipped to its range
    STALE = 2  #: the sample is older than the device's timeout
    FAULT = 4  #: the device reports a fault
    DISABLED = 8  #: the actuators are disabled


class CommandMode(str, enum.Enum):
    """What a command's values mean."""

    FORCE = "force"  #: actuator force set-point [N] (the device runs its own force loop)
    PWM = "pwm"  #: PWM duty in [−1, 1] (the host runs the force loop)


@dataclass(frozen=True)
class Measurement:
    """One sample of the device's sensors, per actuator and per finger.

    Attributes:
        t: monotonic timestamp [s].
        q_a: actuated input joints (actuator stroke) [m].
        q_p: passive input joints (potentiometers) [rad].
        tau_a: actuator force sensors [N].
        pad_forces: FSR pad readings, two per finger (proximal, middle) [N].
        status: `DeviceStatus` flags.
    """

    t: float
    q_a: FloatArray
    q_p: FloatArray
    tau_a: FloatArray
    pad_forces: FloatArray
    status: DeviceStatus = DeviceStatus.OK

    @property
    def q(self) -> FloatArray:
        """All input joints, actuated first."""
        return np.concatenate((self.q_a, self.q_p))

    def is_finite(self) -> bool:
        """True when every reading is finite."""
        return bool(np.isfinite(self.t) and np.isfinite(self.q_a).all()
                    and np.isfinite(self.q_p).all() and np.isfinite(self.tau_a).all()
                    and np.isfinite(self.pad_forces).all())


@dataclass(frozen=True)
class DeviceEvent:
    """Something a device did or saw outside the control steps (the handshake, the final
    frame), at ``t`` on the device's clock [s]. ``fault`` marks what went wrong (a heartbeat
    lapse the firmware reported during the handshake): ``qprender run`` reports those."""

    t: float
    what: str
    fault: bool = False


@dataclass(frozen=True)
class Command:
    """One command per actuator.

    Attributes:
        mode: `CommandMode` (force set-point or PWM duty).
        value: per actuator: N for ``FORCE``, duty in [−1, 1] for ``PWM``.
        enable: ``False`` disables the actuators (zero force, brake where there is one).
    """

    mode: CommandMode
    value: FloatArray = field(default_factory=lambda: np.zeros(0))
    enable: bool = True

    @staticmethod
    def zero(mode: CommandMode, m: int, enable: bool = True) -> Command:
        """The zero command: no force, or zero duty."""
        return Command(mode, np.zeros(m), enable)



class Device(ABC):
    """A device: sensors to read, actuators to command.

    Subclasses implement `_read()`, `_write()` and `_close()`; this base class
    provides the checks every backend needs: closed devices refuse to work, ``close()``
    runs once, and a command has the right mode and size.
    """

    #: Registry name of the backend.
    kind: str = ""
    #: Set by ``close()`` when its zero-force, disabled command reached the device.
    final_frame_sent: bool = False

    def __init__(self, kinematics: Kinematics, command_mode: CommandMode,
                 force_limit: float) -> None:
        if not (math.isfinite(force_limit) and force_limit > 0):
            raise ConfigurationError("device.force_limit", "must be finite and > 0 N "
                                     f"(got {force_limit!r})", force_limit)
        self.kinematics = kinematics
        self.command_mode = command_mode
        #: the largest force set-point the device takes [N] (its actuators' rating); the
        #: safety filter's limit by default
        self.force_limit = float(force_limit)
        self._closed = False
        #: what the device did outside the control steps (logged by ``qprender run``)
        self.events: list[DeviceEvent] = []
        self._subscribers: list[Callable[[DeviceEvent], None]] = []

    def subscribe(self, callback: Callable[[DeviceEvent], None]) -> None:
        """Call ``callback`` with every `DeviceEvent` from now on, as it happens (a
        controller pushes them to its listeners)."""
        self._subscribers.append(callback)

    def _event(self, what: str, fault: bool = False) -> None:
        """Record what the device did or saw, at its clock's time, and push it."""
        event = DeviceEvent(self.now(), what, fault)
        self.events.append(event)
        log.log(logging.WARNING if fault else logging.INFO, "%s: %s", type(self).__name__,
                what)
        for callback in self._subscribers:
            callback(event)

    @property
    def m(self) -> int:
        """Number of actuators."""
        return self.kinematics.m

    @property
    def closed(self) -> bool:
        return self._closed

    def read(self) -> Measurement:
        """The latest sensor sample."""
        if self._closed:
            raise DeviceError(f"{type(self).__name__} is closed")
        return self._read()

    def write(self, command: Command) -> None:
        """Send one command (its mode must be the device's ``command_mode``)."""
        if self._closed:
            raise DeviceError(f"{type(self).__name__} is closed")
        if command.mode is not self.command_mode:
            raise ConfigurationError("command.mode", f"this device takes {self.command_mode.value}"
                                     f" commands, got {command.mode.value}", command.mode)
        if command.value.shape != (self.m,):
            raise ConfigurationError("command.value", f"needs {self.m} values, got "
                                     f"{command.value.shape}", command.value)
        self._write(command)

    def now(self) -> float:
        """The device's clock [s], the time base of `Measurement.t` (default: the
        host's ``time.monotonic()``; a simulator returns its simulated time)."""
        return time.monotonic()

    def arm(self) -> None:  # noqa: B027
        """The connect handshake, called right before the first control period (default:
        nothing to do). A device with a watchdog starts its heartbeat here, so that nothing
        slow lies between arming and the loop.

        Raises:
            DeviceError: the device cannot be armed (it names why).
        """

    def estop(self) -> None:
        """Emergency stop: zero force and disabled at once, then close. Safe to call more
        than once, and after ``close()``."""
        if self._closed:
            return
        try:
            self._write(Command.zero(self.command_mode, self.m, enable=False))
        finally:
            self.close()

    def close(self) -> None:
        """Bring the device to a safe state and release it. Safe to call more than once."""
        if self._closed:
            return
        try:
            self._close()
        finally:
            self._closed = True

    def __enter__(self) -> Device:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    @abstractmethod
    def _read(self) -> Measurement: ...

    @abstractmethod
    def _write(self, command: Command) -> None: ...

    def _close(self) -> None:  # noqa: B027
        """Backend-specific shutdown (default: nothing)."""
