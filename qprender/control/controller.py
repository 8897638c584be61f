"""One control step (docs/control-loop.md): measurement → kinematics → scenario target → stiffness
estimate → Renderer.step → safety filter → force loop (PWM devices) → command.

Faults found on the way (NaN or stale measurements, a failed closure solve, a renderer
fallback, deadline misses, a device fault) are handed to the `SafetyFilter`, which
decides what reaches the device. Nothing here raises for numeric trouble.
"""

from __future__ import annotations

import itertools
import time
from collections import deque
from collections.abc import Callable, Iterable, MutableSequence, Sequence
from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..device import Command, CommandMode, Device, DeviceStatus, Measurement
from ..render import Renderer
from ..scenarios.base import Scenario
from ..state import Proxy, RenderState
from ..strategies import OperationalSpace, StiffnessEstimator
from .force_loop import ForceLoop
from .listener import LoopEvent, StepListener, as_listener, listener_name
from .safety import Fault, SafetyFilter, SafetyLimits, SafetyMode


@dataclass
class StepRecord:
    """What one control step saw and did.

    Attributes:
        t: the measurement's timestamp [s].
        x: reconstructed pose [rad] (NaN when unavailable).
        x_d: target pose [rad].
        proxy: the renderer's result (``None`` when the step did not render).
        force: the filtered force set-point [N].
        command: what was sent.
        faults: faults seen this step.
        mode: the safety filter's mode.
        tau_sensed: actuator force sensors [N].
        q_a: sensed actuator stroke [m].
        compute_time: read → render → filter, up to the write [s] (a simulated device's
            physics runs inside ``write`` and is not counted).
        measurement: the measurement the step read (input joints, pad forces).
        host_t: the host's monotonic clock at the read [s].
        detail: what went wrong, when an error inside the step became a fault.
        state: the [`RenderState`][qprender.state.RenderState] the step rendered from (J at the
            pose, with its LU factors), ``None`` when it did not render; kept so that a
            trace needs no second Jacobian (``state.rendered_torque(tau_sensed)`` is the
            torque the device applied on the finger).
    """

    t: float
    x: FloatArray
    x_d: FloatArray
    proxy: Proxy | None
    force: FloatArray
    command: Command
    faults: frozenset[Fault]
    mode: SafetyMode
    tau_sensed: FloatArray
    q_a: FloatArray
    compute_time: float = 0.0
    measurement: Measurement | None = None
    host_t: float = float("nan")
    detail: str = ""
    state: RenderState | None = None


#: Periods the device may report DISABLED while it is commanded enabled (the round trip of
#: a command); one more is a device fault.
DISABLED_GRACE = 3
#: How many step records a `Controller` keeps by default (the most recent ones).
RECENT_RECORDS = 10_000

#: Faults after which the step does not render.
_NO_RENDER = frozenset({Fault.NON_FINITE_MEASUREMENT, Fault.STALE_MEASUREMENT,
                        Fault.LINK_LOST, Fault.DEVICE_FAULT})


def _lost_measurement(n_a: int, n_p: int, pads: int) -> Measurement:
    nan = float("nan")
    return Measurement(nan, np.full(n_a, nan), np.full(n_p, nan), np.full(n_a, nan),
                       np.full(pads, nan), DeviceStatus.FAULT)


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


@runtime_checkable
class OnlineEstimator(StiffnessEstimator, Protocol):
    """What the controller feeds each step: a K_st estimator that learns online
    ([`qprender.stiffness`][qprender.stiffness])."""

    def update(self, x: ArrayLike, gamma: ArrayLike) -> None:
        """One sample: the pose x [rad] and the torque γ the user felt [N·m]."""
        ...


class Controller:
    """The control loop's step, over the device interface only.

    Nothing inside `step()` escapes as an exception: a failed read or write is a lost
    link (the safe state), an error in the kinematics a ``kinematics`` fault, any other
    error a ``step_error`` fault (both hold, then the safe state). On a hand, a fault of
    any finger applies to the whole hand (docs/safety.md).

    Args:
        device: any [`Device`][qprender.device.Device].
        renderer: the [`Renderer`][qprender.Renderer].
        scenario: gives the target pose.
        safety: the `SafetyFilter` (default: limits from the device's force limit).
        dt: control period [s].
        force_loop: the PI loop, required for PWM devices.
        estimator: an `OnlineEstimator` of K_st (fed the sensed device torque); by
            default the renderer's own, when its strategy's estimator learns online (has
            ``update``).
        records: keeps step records for inspection: by default (``"recent"``) the last
            `RECENT_RECORDS` (a ring, so memory stays flat over any run length); a
            list keeps every step (a study trial asks for that); ``None`` keeps none.
        listeners: [`StepListener`][qprender.control.listener.StepListener] objects (or plain
            callables of the records), handed every step's record right after the command
            is written and every safety and device event as it happens (the log writer,
            the run summary, a progress display); see `add_listener()`. A listener
            that raises is dropped, and the next step trips the safe state
            (``listener_error``, its error in the detail): a run whose log cannot be
            written stops at once, never silently.
    """

    def __init__(self, device: Device, renderer: Renderer, scenario: Scenario, dt: float,
                 safety: SafetyFilter | None = None, force_loop: ForceLoop | None = None,
                 estimator: OnlineEstimator | None = None,
                 records: MutableSequence[StepRecord] | Literal["recent"] | None = "recent",
                 listeners: Iterable[StepListener | Callable[[StepRecord], None]] = ()
                 ) -> None:
        self.device, self.renderer, self.scenario, self.dt = device, renderer, scenario, dt
        kin = device.kinematics
        self.safety: SafetyFilter = safety or SafetyFilter(
            SafetyLimits(max_force=device.force_limit), kin.m, dt)
        if device.command_mode is CommandMode.PWM and force_loop is None:
            raise ValueError("a PWM device needs a ForceLoop")
        self.force_loop = force_loop
        own = renderer.strategy.estimator if isinstance(renderer.strategy, OperationalSpace) \
            else None
        if estimator is None and isinstance(own, OnlineEstimator):
            estimator = own  # one that learns: fed every step
        self.estimator: OnlineEstimator | None = estimator
        self.records: MutableSequence[StepRecord] | None = (
            deque(maxlen=RECENT_RECORDS) if isinstance(records, str) else records)
        self.listeners: list[StepListener] = [as_listener(x) for x in listeners]
        self._previous: Measurement | None = None
        self._x: FloatArray | None = None
        self._clock: Callable[[], float] = time.monotonic
        self._enabled_streak = 0
        self._link_lost = False
        self._listener_failed = ""
        self._failed: list[StepListener] = []
        self.safety.subscribe(self._push_event)
        device.subscribe(self._push_event)
        scenario.reset()

    def add_listener(self, listener: StepListener | Callable[[StepRecord], None]) -> None:
        """Hand ``listener`` every step's record and every event from now on (a plain
        callable is called with each record)."""
        self.listeners.append(as_listener(listener))

    def stop_listeners(self) -> None:
        """The run is over: call every listener's ``stop`` once (the log is closed), in
        order; one that raises does not keep the others from stopping."""
        listeners, self.listeners = self.listeners, []
        for listener in listeners:
            try:
                listener.stop()
            except Exception as exc:
                self._listener_failed = self._listener_failed or _failure(listener, exc)

    def _push_event(self, event: LoopEvent) -> None:
        for listener in self.listeners:
            try:
                listener.on_event(event)
            except Exception as exc:  # never a broken step: the next one trips the safe state
                self._drop(listener, exc)
        self._remove_failed()

    def _drop(self, listener: StepListener, exc: Exception) -> None:
        self._failed.append(listener)
        self._listener_failed = self._listener_failed or _failure(listener, exc)

    def _remove_failed(self) -> None:
        if self._failed:
            for listener in self._failed:
                if listener in self.listeners:
                    self.listeners.remove(listener)  # it is not called again
            self._failed.clear()

    def start(self, clock: Callable[[], float] | None = None) -> None:
        """Arm right before the first period: the device's handshake
        ([`arm()`][qprender.device.Device.arm]), then the safety filter's engage ramp from
        zero. ``clock`` is the runner's clock [s] (the real-time runner passes its own, so
        that the age of a sample is measured on it); default ``time.monotonic``."""
        self._clock = clock or time.monotonic
        self.device.arm()
        self.safety.rearm()

    def step(self, now: float | None = None, deadline_misses: int = 0) -> StepRecord:
        """One period.

        Args:
            now: the tick's time on the runner's clock [s] (the real-time runner's); the
                time the step takes after it adds to the sample's age. ``None`` on a
                simulated clock.
            deadline_misses: deadlines missed just before this step.
        """
        start = time.perf_counter()
        dev, kin = self.device, self.device.kinematics
        m, limits = kin.m, self.safety.limits
        faults: set[Fault] = set()
        detail = ""
        host_t = self._clock()
        try:
            meas = dev.read()
            age = dev.now() - meas.t
        except Exception as exc:  # a closed bus, a driver error: the link is lost
            meas, age = _lost_measurement(m, kin.n - m, 2 * m), 0.0
            faults.add(Fault.LINK_LOST)
            detail = _describe(exc)
        if not faults:
            faults |= self._status_faults(meas, age, now)
            if Fault.LISTENER_ERROR in faults:
                detail = self._listener_failed
        x = np.full(kin.n, np.nan)
        x_d = np.full(kin.n, np.nan)
        proxy: Proxy | None = None
        rendered: RenderState | None = None
        desired = np.full(m, np.nan)
        if not faults & _NO_RENDER:
            stage = Fault.KINEMATICS
            try:
                x = kin.forward(meas.q, self._x)
                J = kin.jacobian(meas.q, x)
                prev = self._previous
                qdot_a = np.zeros(m) if prev is None else (meas.q_a - prev.q_a) / self.dt
                state = RenderState.from_jacobian(x, J, m, qdot_a, self.dt)
                stage = Fault.STEP_ERROR
                x_d = np.asarray(self.scenario.target(meas.t, x), dtype=np.float64)
                if self.estimator is not None:
                    self.estimator.update(x, state.rendered_torque(meas.tau_a))
                proxy = self.renderer.step(state, x_d)
            except Exception as exc:  # nothing escapes the step: a fault with a reaction
                faults.add(stage)
                detail = _describe(exc)
                proxy = None
            else:
                if not proxy.status.is_solver_answer:
                    faults.add(Fault.SOLVER_FALLBACK)
                desired = proxy.tau_a
                rendered = state
                self._x = x
        late = 0.0 if now is None else self._clock() - now
        if age + late > limits.stale_after:  # the step overran: its sample is too old
            faults.add(Fault.STALE_MEASUREMENT)
            detail = detail or (f"the sample was {1e3 * (age + late):.1f} ms old at the write "
                                f"({1e3 * late:.1f} ms after the tick)")
        out = self.safety.filter(meas.t, desired, frozenset(faults), deadline_misses, host_t,
                                 detail)
        self.renderer.applied(out.force if out.enable else np.zeros(m))
        command = self._command(out.force, out.enable, out.mode, meas)
        compute = time.perf_counter() - start  # the controller's own work, before the write
        try:
            dev.write(command)
        except Exception as exc:
            self._link_lost = True  # the next step trips the safe state
            detail = detail or _describe(exc)
        self._enabled_streak = self._enabled_streak + 1 if command.enable else 0
        if not out.faults & _NO_RENDER:
            self._previous = meas
        record = StepRecord(meas.t, x, x_d, proxy, out.force, command, out.faults,
                            out.mode, meas.tau_a, meas.q_a, compute, meas, host_t, detail,
                            rendered)
        if self.records is not None:
            self.records.append(record)
        for listener in self.listeners:
            try:
                listener.on_step(record)
            except Exception as exc:  # never a broken step: the next one trips the safe state
                self._drop(listener, exc)
        self._remove_failed()
        return record

    def _status_faults(self, meas: Measurement, age: float, now: float | None) -> set[Fault]:
        """The faults a measurement shows: its values, its device status, its age."""
        faults: set[Fault] = set()
        if self._link_lost:
            faults.add(Fault.LINK_LOST)
        if self._listener_failed:
            faults.add(Fault.LISTENER_ERROR)
        if not meas.is_finite():
            faults.add(Fault.NON_FINITE_MEASUREMENT)
        status = meas.status
        if status & DeviceStatus.FAULT:
            faults.add(Fault.DEVICE_FAULT)
        if status & DeviceStatus.DISABLED and self._enabled_streak > DISABLED_GRACE:
            faults.add(Fault.DEVICE_FAULT)  # the device disabled itself
        elapsed = 0.0 if now is None else self._clock() - now
        prev = self._previous
        # a sample older than stale_after, or one whose time went back; the same sample
        # twice (an asynchronous device sent nothing new this period) is fine while fresh
        if (status & DeviceStatus.STALE or not age + elapsed <= self.safety.limits.stale_after
                or (prev is not None and not meas.t >= prev.t)):
            faults.add(Fault.STALE_MEASUREMENT)
        return faults

    def _command(self, force: FloatArray, enable: bool, mode: SafetyMode,
                 meas: Measurement) -> Command:
        dev = self.device
        if dev.command_mode is CommandMode.FORCE:
            return Command(CommandMode.FORCE, force, enable)
        assert self.force_loop is not None
        if mode is SafetyMode.SAFE or not enable:
            self.force_loop.reset()
            return Command(CommandMode.PWM, np.zeros(dev.m), False)
        duty = self.force_loop.update(force, meas.tau_a, self.dt)
        if not np.isfinite(duty).all():  # a non-finite sensed force: no duty at all
            self.force_loop.reset()
            duty = np.zeros(dev.m)
        return Command(CommandMode.PWM, duty, enable)


def _failure(listener: StepListener, exc: Exception) -> str:
    return f"a listener of the steps failed ({listener_name(listener)}): {_describe(exc)}"


def delivered_works(records: Sequence[StepRecord]) -> FloatArray:
    """Work of each actuator on the finger over a run [J]: Σ force_k (q_a,k+1 − q_a,k), from
    the filtered force set-points and the sensed stroke (steps whose strokes are not all
    finite are left out)."""
    total = np.zeros(len(records[0].force) if records else 0)
    for a, b in itertools.pairwise(records):
        if np.isfinite(b.q_a).all() and np.isfinite(a.q_a).all():
            total += a.force * (b.q_a - a.q_a)
    return total

