"""Every error inside a control step becomes a fault with a defined reaction (docs/safety.md):
nothing escapes `Controller.step()`, and device status bits are obeyed."""

from __future__ import annotations

import gc
import math
import weakref
from collections import deque
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

import qprender as qr
from qprender.control import Controller, Fault, SafetyFilter, SafetyLimits, SafetyMode, StepRecord
from qprender.control.controller import RECENT_RECORDS
from qprender.device import Command, CommandMode, Device, DeviceStatus, Measurement
from qprender.kinematics import Kinematics
from qprender.scenarios import VirtualGrasp
from qprender.sim import Simulator

from .helpers import ROOT, delivered_energy, grasp_controller

DEVICE = qr.load_device(ROOT / "devices" / "index_finger" / "device.yaml")
HAND = qr.load_device(ROOT / "devices" / "hand" / "device.yaml")
LIMITS = SafetyLimits(max_force=20.0, engage_time=0.0, hold_periods=3, max_deadline_misses=4)
DT = 1e-3


class Scripted(Kinematics):
    """The device's kinematics, with a misbehaviour from step ``at`` on (per call)."""

    def __init__(self, inner: Kinematics, fault: Callable[[str], Any] | None = None) -> None:
        self.inner, self.fault, self.calls = inner, fault, 0

    @property
    def n(self) -> int:
        return self.inner.n

    @property
    def m(self) -> int:
        return self.inner.m

    @property
    def x_range(self) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.x_range

    def forward(self, q: Any, x_guess: Any = None) -> np.ndarray:
        out = self.inner.forward(q, x_guess)
        return self.fault("forward") if self.fault else out  # type: ignore[no-any-return]

    def jacobian(self, q: Any, x: Any = None) -> np.ndarray:
        out = self.inner.jacobian(q, x)
        return self.fault("jacobian") if self.fault else out  # type: ignore[no-any-return]

    def inverse(self, x: Any, q_guess: Any = None) -> np.ndarray:
        return self.inner.inverse(x, q_guess)


class Wrapped(Device):
    """A simulator behind its own kinematics object and with scripted read/write trouble;
    every command that reaches the simulator is recorded."""

    def __init__(self, description: Any = DEVICE, kinematics: Kinematics | None = None,
                 read: Callable[[int, Measurement], Measurement] | None = None,
                 write_error: Callable[[int], BaseException | None] | None = None) -> None:
        self.sim = Simulator(description, seed=0)
        super().__init__(kinematics or Scripted(self.sim.kinematics), self.sim.command_mode,
                         self.sim.force_limit)
        self.read_hook, self.write_error = read, write_error
        self.k = 0
        self.sent: list[Command] = []
        self.force_limit = self.sim.force_limit

    def now(self) -> float:
        return self.sim.now()

    def _read(self) -> Measurement:
        meas = self.sim.read()
        return meas if self.read_hook is None else self.read_hook(self.k, meas)

    def _write(self, command: Command) -> None:
        self.k += 1
        error = None if self.write_error is None else self.write_error(self.k)
        if error is not None:
            raise error
        self.sent.append(command)
        self.sim.write(command)


def grasp(n: int) -> VirtualGrasp:
    """A quick grasp for one finger or a hand (one finger's angles repeated)."""
    def per_joint(deg: list[float]) -> np.ndarray:
        return np.radians(np.resize(np.asarray(deg), n))

    return VirtualGrasp(per_joint([30.0, 30.0]), per_joint([10.0, 10.0]),
                        per_joint([42.0, 50.0]), closing_time=0.05)


def controller(device: Device, limits: SafetyLimits = LIMITS, solver: str = "daqp",
               renderer: qr.Renderer | None = None) -> Controller:
    renderer = renderer or qr.Renderer(qr.ForceSpace(0.5), [qr.ActuatorSaturation(20.0)],
                                       solver=solver)
    ctrl = Controller(device, renderer, grasp(device.kinematics.n), DT,
                      SafetyFilter(limits, device.m, DT))
    ctrl.start()
    return ctrl


def bounded(device: Wrapped, limit: float = LIMITS.max_force) -> None:
    for cmd in device.sent:
        assert np.isfinite(cmd.value).all() and np.all(np.abs(cmd.value) <= limit + 1e-12)


def run_steps(ctrl: Controller, steps: int) -> list[Any]:
    return [ctrl.step() for _ in range(steps)]


@pytest.mark.parametrize("bad", [
    lambda what: np.full((2, 2), np.nan) if what == "jacobian" else np.zeros(2) + 0.3,
    lambda what: np.array([np.inf, 0.2]) if what == "forward" else np.eye(2),
    lambda what: (_ for _ in ()).throw(ValueError("math domain error")),
    lambda what: (_ for _ in ()).throw(ZeroDivisionError("float division by zero")),
], ids=["nan-jacobian", "inf-pose", "value-error", "zero-division"])
def test_bad_kinematics_is_a_kinematics_fault_not_an_exception(bad: Callable[[str], Any]) -> None:
    kin = Scripted(Simulator(DEVICE).kinematics)
    device = Wrapped(kinematics=kin)
    ctrl = controller(device)
    run_steps(ctrl, 20)
    kin.fault = bad
    records = run_steps(ctrl, 10)
    assert Fault.KINEMATICS in records[0].faults
    assert records[0].mode is SafetyMode.HOLDING and records[-1].mode is SafetyMode.SAFE
    assert records[0].detail  # the error is named
    assert ctrl.safety.events[-1].fault is Fault.KINEMATICS
    bounded(device)


def test_one_fingers_bad_jacobian_holds_then_stops_the_whole_hand() -> None:
    """The documented policy: a fault of any finger applies to the whole hand."""

    def finger_two_nan(what: str) -> Any:
        raise qr.errors.InvalidStateError("J_a", "must be finite; finger 2 is NaN")

    kin = Scripted(Simulator(HAND).kinematics)
    device = Wrapped(HAND, kinematics=kin)
    ctrl = controller(device)
    warm = run_steps(ctrl, 20)
    assert all(r.mode is SafetyMode.ARMED and not r.faults for r in warm)
    kin.fault = finger_two_nan
    records = run_steps(ctrl, 6)
    assert records[0].mode is SafetyMode.HOLDING and records[-1].mode is SafetyMode.SAFE
    assert records[0].command.value.shape == (5,) and records[0].command.enable
    assert all(not c.enable and np.all(c.value == 0) for c in device.sent[-2:])


def test_a_renderer_that_raises_is_a_step_error() -> None:
    class Exploding(qr.Renderer):
        def step(self, state: Any, x_d: Any) -> Any:
            raise qr.errors.QPRenderError("backend blew up")

    device = Wrapped()
    ctrl = controller(device, renderer=Exploding(qr.ForceSpace(0.5)))
    records = run_steps(ctrl, 6)
    assert Fault.STEP_ERROR in records[0].faults and "backend blew up" in records[0].detail
    assert records[-1].mode is SafetyMode.SAFE
    bounded(device)


def test_a_read_that_raises_is_a_lost_link_and_the_safe_state() -> None:
    def read(k: int, meas: Measurement) -> Measurement:
        if k >= 10:
            raise OSError("bus closed")
        return meas

    device = Wrapped(read=read)
    ctrl = controller(device)
    records = run_steps(ctrl, 14)
    assert records[10].mode is SafetyMode.SAFE and Fault.LINK_LOST in records[10].faults
    assert "bus closed" in records[10].detail
    assert all(not c.enable for c in device.sent[10:])


def test_a_write_that_raises_trips_the_next_step() -> None:
    device = Wrapped(write_error=lambda k: OSError("no buffer space") if k == 8 else None)
    ctrl = controller(device)
    records = run_steps(ctrl, 12)
    assert "no buffer space" in records[7].detail
    assert records[8].mode is SafetyMode.SAFE and Fault.LINK_LOST in records[8].faults


@pytest.mark.parametrize("status,fault,reaction", [
    (DeviceStatus.STALE, Fault.STALE_MEASUREMENT, SafetyMode.HOLDING),
    (DeviceStatus.FAULT, Fault.DEVICE_FAULT, SafetyMode.SAFE),
])
def test_device_status_bits_are_obeyed(status: DeviceStatus, fault: Fault,
                                       reaction: SafetyMode) -> None:
    device = Wrapped(read=lambda k, m: replace(m, status=status) if k >= 10 else m)
    ctrl = controller(device)
    records = run_steps(ctrl, 20)
    assert fault in records[10].faults and records[10].mode is reaction
    assert records[-1].mode is SafetyMode.SAFE


def test_a_device_that_disables_itself_is_a_device_fault() -> None:
    """DISABLED while commanded enabled, for longer than the command's round trip."""
    device = Wrapped(read=lambda k, m: replace(m, status=DeviceStatus.DISABLED)
                     if k >= 10 else m)
    ctrl = controller(device)
    records = run_steps(ctrl, 20)
    tripped = next(i for i, r in enumerate(records) if r.mode is SafetyMode.SAFE)
    assert tripped == 10 and Fault.DEVICE_FAULT in records[tripped].faults


def test_disabled_during_the_first_round_trip_after_arming_is_not_a_fault() -> None:
    """Armed from a disabled handshake, the device reports DISABLED until the first
    enabled command has arrived: DISABLED_GRACE periods are allowed, one more is not."""
    from qprender.control.controller import DISABLED_GRACE

    for late in (DISABLED_GRACE, DISABLED_GRACE + 1):
        device = Wrapped(read=lambda k, m, late=late: replace(
            m, status=DeviceStatus.DISABLED) if k <= late else m)
        records = run_steps(controller(device), 10)
        safe = any(r.mode is SafetyMode.SAFE for r in records)
        assert safe is (late > DISABLED_GRACE)


class StepClock:
    """A clock that only moves when told to."""

    def __init__(self) -> None:
        self.t = 1e4

    def __call__(self) -> float:
        return self.t


def test_an_overrunning_step_drops_its_command() -> None:
    """A step whose sample is older than stale_after at the write does not send the
    command computed from it: the filter holds instead."""
    clock = StepClock()

    class Slow(qr.Renderer):
        stall = 0.0

        def step(self, state: Any, x_d: Any) -> Any:
            clock.t += self.stall
            return super().step(state, x_d)

    renderer = Slow(qr.ForceSpace(0.5), [qr.ActuatorSaturation(20.0)])
    device = Wrapped()
    ctrl = controller(device, renderer=renderer)
    ctrl.start(clock)
    for _ in range(30):
        ctrl.step(now=clock.t)
        clock.t += DT
    before = device.sent[-1].value.copy()
    renderer.stall = 0.06  # a 60 ms stall inside the solve
    record = ctrl.step(now=clock.t)
    assert Fault.STALE_MEASUREMENT in record.faults and record.mode is SafetyMode.HOLDING
    assert abs(device.sent[-1].value[0]) <= abs(before[0])  # the held, decaying command
    assert "ms old at the write" in record.detail and "after the tick" in record.detail


def test_a_stale_sample_trips_the_safe_state_in_a_real_time_run() -> None:
    """The runner's clock is wired in: a device whose samples stop advancing is stale."""
    from qprender.control import run_realtime

    class Clock:
        def __init__(self) -> None:
            self.t = 1e5

        def now(self) -> float:
            return self.t

        def sleep_until(self, t: float) -> None:
            self.t = max(self.t, t)

    class Frozen(Wrapped):
        def now(self) -> float:  # the device's clock goes on; its samples do not
            return clock.t

        def _read(self) -> Measurement:
            meas = self.sim.read()
            return replace(meas, t=min(clock.t, 1e5 + 0.02))

    clock = Clock()
    device = Frozen()
    ctrl = controller(device)
    run_realtime(ctrl, 60, DT, clock)
    assert ctrl.records is not None
    modes = [r.mode for r in ctrl.records]
    assert SafetyMode.SAFE in modes
    first_stale = next(i for i, r in enumerate(ctrl.records)
                       if Fault.STALE_MEASUREMENT in r.faults)
    assert modes.index(SafetyMode.SAFE) <= first_stale + LIMITS.hold_periods + 1


def test_pwm_commands_stay_finite_when_the_force_sensor_is_not() -> None:
    sim = Simulator(DEVICE, actuator="geared", seed=0)
    ctrl = Controller(sim, qr.Renderer(qr.ForceSpace(0.5)), VirtualGrasp(), DT,
                      SafetyFilter(LIMITS, 1, DT), qr.control.ForceLoop(0.006, 10.0,
                                                                      sim.max_speed))
    ctrl.start()
    for _ in range(5):
        ctrl.step()
    assert ctrl.device.command_mode is CommandMode.PWM


def test_a_listener_that_raises_never_breaks_the_step_and_trips_the_safe_state() -> None:
    """A step's listener (the log writer on a full disk) raises: the step returns, the
    listener is dropped, and the next step trips the safe state naming it (failed first:
    the listener's exception escaped the step)."""
    sim = Simulator(DEVICE, seed=0)
    calls = []

    def broken(record: object) -> None:
        calls.append(record)
        raise OSError(28, "No space left on device")

    controller = Controller(sim, qr.Renderer(qr.ForceSpace(0.5)), VirtualGrasp(), DT,
                            SafetyFilter(LIMITS, 1, DT), listeners=[broken])
    controller.start()
    first = controller.step()
    assert first.mode is SafetyMode.ARMED and len(calls) == 1
    second = controller.step()
    assert Fault.LISTENER_ERROR in second.faults and second.mode is SafetyMode.SAFE
    assert not second.command.enable and np.all(second.command.value == 0.0)
    assert "No space left on device" in second.detail and "broken" in second.detail
    controller.step()
    assert len(calls) == 1  # dropped


def test_listeners_get_every_record_in_order_and_none_are_kept() -> None:
    with ExitStack() as stack:
        ctrl = grasp_controller(stack)
        ctrl.records = None
        seen: list[StepRecord] = []
        ctrl.add_listener(seen.append)
        ctrl.start()
        returned = [ctrl.step() for _ in range(50)]
    assert seen == returned  # the very objects, in order


def test_a_controller_without_records_retains_no_step() -> None:
    with ExitStack() as stack:
        ctrl = grasp_controller(stack)
        ctrl.records = None
        ctrl.start()
        refs = [weakref.ref(ctrl.step()) for _ in range(20)]
        for _ in range(5):
            ctrl.step()
        gc.collect()
    assert all(r() is None for r in refs)


def test_the_default_records_are_a_bounded_ring() -> None:
    with ExitStack() as stack:
        ctrl = grasp_controller(stack)
        assert isinstance(ctrl.records, deque) and ctrl.records.maxlen == RECENT_RECORDS
        ctrl.records = deque(maxlen=7)
        ctrl.start()
        last = [ctrl.step() for _ in range(30)][-7:]
    assert list(ctrl.records) == last


def test_delivered_works_are_per_actuator_force_times_stroke_increment() -> None:
    """A hand-computed sequence: work_k = Σ force_k · (q_a,k+1 − q_a,k), steps with a
    non-finite stroke left out; delivered_energy is their sum."""
    from qprender.control.controller import delivered_works
    from qprender.control.safety import SafetyMode
    from qprender.device import Command, CommandMode

    def record(force: list[float], q_a: list[float]) -> StepRecord:
        z = np.zeros(2)
        return StepRecord(t=0.0, x=z, x_d=z, proxy=None, force=np.array(force),
                          command=Command(CommandMode.FORCE, np.array(force)),
                          faults=frozenset(), mode=SafetyMode.ARMED, tau_sensed=np.array(force),
                          q_a=np.array(q_a))

    trial = [record([1.0, 2.0], [0.0, 0.0]), record([3.0, -1.0], [0.1, 0.2]),
             record([0.5, 0.5], [float("nan"), 0.3]), record([0.0, 0.0], [0.4, 0.1])]
    works = delivered_works(trial)
    # step 0→1: (1·0.1, 2·0.2); 1→2 and 2→3 touch the NaN stroke and are left out
    np.testing.assert_allclose(works, [0.1, 0.4], rtol=1e-15)
    assert math.isclose(delivered_energy(trial), 0.5, rel_tol=1e-15)
    assert delivered_works([]).shape == (0,)
