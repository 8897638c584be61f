"""The safety filter and the loop runners (docs/safety.md): every command that reaches the device
is finite and within limits; every fault has a defined, logged reaction."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr
from qprender.control import (
    Controller,
    Fault,
    SafetyFilter,
    SafetyLimits,
    SafetyMode,
)
from qprender.device import Command, DeviceStatus, Measurement
from qprender.scenarios import Scenario, VirtualGrasp
from qprender.sim import Simulator

from .helpers import FINGER_FILE

DEVICE = qr.load_device(FINGER_FILE)
LIMITS = SafetyLimits(max_force=20.0, max_slew=2000.0, engage_time=0.05, hold_periods=3,
                      max_deadline_misses=4)
DT = 1e-3


def test_engage_ramp_and_slew_limit() -> None:
    f = SafetyFilter(LIMITS, 1, DT)
    outs = [f.filter(k * DT, [50.0]).force[0] for k in range(100)]
    assert outs[0] == 0.0
    assert np.all(np.diff(outs) <= LIMITS.max_slew * DT + 1e-12)
    assert max(outs) == pytest.approx(LIMITS.max_force)
    ramp = [min(1.0, k * DT / LIMITS.engage_time) * LIMITS.max_force for k in range(100)]
    assert np.all(np.array(outs) <= np.array(ramp) + 1e-12)


def test_the_slew_limit_binds() -> None:
    """No ramp, a step in the desired force: the set-point moves max_slew·dt per period."""
    f = SafetyFilter(replace(LIMITS, engage_time=0.0, max_slew=500.0), 1, DT)
    outs = [f.filter(k * DT, [15.0]).force[0] for k in range(40)]
    assert outs[:3] == pytest.approx([0.5, 1.0, 1.5])
    assert outs[-1] == pytest.approx(15.0) and max(outs) <= 15.0


def test_hold_decays_to_zero_then_safe_latched_until_rearm() -> None:
    f = SafetyFilter(replace(LIMITS, engage_time=0.0), 1, DT)
    for k in range(20):
        f.filter(k * DT, [5.0])
    held = [f.filter(0.02 + k * DT, [5.0], frozenset({Fault.STALE_MEASUREMENT}))
            for k in range(LIMITS.hold_periods)]
    assert all(o.mode is SafetyMode.HOLDING and o.enable for o in held)
    H = LIMITS.hold_periods
    # a linear decay from the last command: 5·(H+1−k)/(H+1), never the old command again
    assert [o.force[0] for o in held] == pytest.approx([5.0 * (H + 1 - k) / (H + 1)
                                                        for k in range(1, H + 1)])
    out = f.filter(0.03, [5.0], frozenset({Fault.STALE_MEASUREMENT}))
    assert out.mode is SafetyMode.SAFE and out.force[0] == 0.0 and not out.enable
    assert f.filter(0.04, [5.0]).mode is SafetyMode.SAFE  # latched: a good sample is not enough
    assert [e.fault for e in f.events] == [Fault.STALE_MEASUREMENT, Fault.STALE_MEASUREMENT]
    f.rearm()
    assert f.filter(0.05, [5.0]).mode is SafetyMode.ARMED


@settings(max_examples=200)
@given(origin=st.floats(1e3, 1e7), engage=st.floats(0.005, 0.5),
       slew=st.floats(100.0, 1e5))
def test_engage_ramp_holds_on_any_clock_origin(origin: float, engage: float,
                                               slew: float) -> None:
    """A device's clock reads seconds since boot: the ramp still starts from zero at the
    first sample and never exceeds k·dt/engage_time · max_force."""
    limits = SafetyLimits(25.0, max_slew=slew, engage_time=engage)
    f = SafetyFilter(limits, 1, DT)
    for k in range(int(engage / DT) + 3):
        out = f.filter(origin + k * DT, [100.0]).force[0]
        assert out <= min(1.0, k * DT / engage) * 25.0 + 1e-9


def test_rearm_ramps_again_from_zero_on_a_late_clock() -> None:
    f = SafetyFilter(LIMITS, 1, DT)
    for k in range(200):
        f.filter(5e4 + k * DT, [10.0])
    f.filter(5e4 + 0.2, [10.0], frozenset({Fault.DEVICE_FAULT}))
    f.rearm()
    assert f.filter(5e4 + 0.3, [10.0]).force[0] == 0.0
    assert f.filter(5e4 + 0.301, [10.0]).force[0] <= DT / LIMITS.engage_time * 20.0 + 1e-12


def test_an_intermittent_fault_reaches_the_safe_state() -> None:
    """NaN on every second sample: each fault clears within the hold, but more than
    max_window_faults faulty periods in the window trip the safe state."""
    limits = replace(LIMITS, engage_time=0.0, fault_window=100, max_window_faults=10)
    f = SafetyFilter(limits, 1, DT)
    modes = []
    for k in range(60):
        faults = frozenset({Fault.NON_FINITE_MEASUREMENT}) if k % 2 else frozenset()
        modes.append(f.filter(k * DT, [5.0], faults).mode)
    assert modes[21] is SafetyMode.SAFE and SafetyMode.SAFE not in modes[:21]
    assert "faulty periods" in f.events[-1].action


def test_overload_trips_on_the_window_of_deadline_misses() -> None:
    """A loop needing 1.5 periods per step misses every other tick, never 2 in a row; the
    window count trips it."""
    limits = replace(LIMITS, engage_time=0.0, max_deadline_misses=2, fault_window=100,
                     max_window_misses=20)
    f = SafetyFilter(limits, 1, DT)
    modes = [f.filter(k * DT, [5.0], missed=k % 2).mode for k in range(100)]
    assert SafetyMode.SAFE in modes and SafetyMode.SAFE not in modes[:41]
    assert f.events[-1].fault is Fault.DEADLINE_MISSES


def test_a_fault_that_clears_within_the_hold_resumes() -> None:
    f = SafetyFilter(replace(LIMITS, engage_time=0.0), 1, DT)
    f.filter(0.0, [1.0])
    f.filter(0.001, [1.0], frozenset({Fault.KINEMATICS}))
    assert f.filter(0.002, [1.0]).mode is SafetyMode.ARMED


@pytest.mark.parametrize("fault", [Fault.DEVICE_FAULT, Fault.DEADLINE_MISSES])
def test_trip_faults_go_to_the_safe_state_at_once(fault: Fault) -> None:
    f = SafetyFilter(LIMITS, 2, DT)
    out = f.filter(0.0, [1.0, 1.0], frozenset({fault}))
    assert out.mode is SafetyMode.SAFE and not out.enable and np.all(out.force == 0.0)
    assert f.events[-1].fault is fault


def test_a_solver_fallback_passes_the_guarded_command_and_is_logged() -> None:
    f = SafetyFilter(replace(LIMITS, engage_time=0.0), 1, DT)
    out = f.filter(0.0, [1.0], frozenset({Fault.SOLVER_FALLBACK}))
    assert out.mode is SafetyMode.ARMED and out.force[0] == 1.0
    assert f.events[-1].fault is Fault.SOLVER_FALLBACK


class Recording(Simulator):
    """The simulator, with every command that reaches it recorded, and corrupted readings
    on a schedule: slot → bad value per step."""

    def __init__(self, schedule: dict[int, tuple[str, float]], **kw: object) -> None:
        super().__init__(DEVICE, **kw)  # type: ignore[arg-type]
        self.schedule = schedule
        self.sent: list[Command] = []
        self.step_no = 0

    def _read(self) -> Measurement:
        m = super()._read()
        slot, value = self.schedule.get(self.step_no, ("", 0.0))
        self.step_no += 1
        if slot == "q_a":
            return replace(m, q_a=np.full_like(m.q_a, value))
        if slot == "q_p":
            return replace(m, q_p=np.full_like(m.q_p, value))
        if slot == "tau_a":
            return replace(m, tau_a=np.full_like(m.tau_a, value))
        if slot == "pads":
            return replace(m, pad_forces=np.full_like(m.pad_forces, value))
        if slot == "t":
            return replace(m, t=m.t - 1.0)  # an old sample: stale
        if slot == "fault":
            return replace(m, status=DeviceStatus.FAULT)
        return m

    def _write(self, command: Command) -> None:
        self.sent.append(command)
        super()._write(command)


class BadTarget(Scenario):
    """A target that goes NaN, inf or huge on a schedule."""

    def __init__(self, schedule: dict[int, float]) -> None:
        self.inner, self.schedule, self.k = VirtualGrasp(closing_time=0.1), schedule, 0

    def target(self, t: float, x: np.ndarray) -> np.ndarray:
        value = self.schedule.get(self.k)
        self.k += 1
        xd = self.inner.target(t, x)
        return xd if value is None else np.full_like(xd, value)

    def user_torque(self, t: float, x: np.ndarray) -> np.ndarray:
        return self.inner.user_torque(t, x)


BAD_VALUES = st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1e300, 1e9])


@settings(max_examples=60)
@given(
    schedule=st.dictionaries(st.integers(0, 59), st.tuples(
        st.sampled_from(["q_a", "q_p", "tau_a", "pads", "t", "fault", "target"]), BAD_VALUES),
        max_size=12),
    actuator=st.sampled_from(["force_source", "geared"]),
)
def test_fuzzed_measurements_and_targets_never_reach_the_device_unsafe(
        schedule: dict[int, tuple[str, float]], actuator: str) -> None:
    reads = {k: v for k, v in schedule.items() if v[0] != "target"}
    targets = {k: v[1] for k, v in schedule.items() if v[0] == "target"}
    device = Recording(reads, actuator=actuator, seed=1)
    renderer = qr.Renderer(qr.ForceSpace(0.5), [qr.ActuatorSaturation(25.0)])
    loop = qr.control.ForceLoop(0.006, 10.0, device.max_speed) if actuator == "geared" else None
    ctrl = Controller(device, renderer, BadTarget(targets), DT, SafetyFilter(LIMITS, 1, DT),
                      loop)
    for _ in range(60):
        ctrl.step()
    for cmd in device.sent:
        assert np.isfinite(cmd.value).all()
        bound = LIMITS.max_force if actuator == "force_source" else 1.0
        assert np.all(np.abs(cmd.value) <= bound + 1e-12)
    # every non-finite reading is seen as such (whichever slot it is in)
    for k, (slot, value) in reads.items():
        if slot in ("q_a", "q_p", "tau_a", "pads") and not np.isfinite(value) and \
                ctrl.records[k].mode is not SafetyMode.SAFE:
            assert Fault.NON_FINITE_MEASUREMENT in ctrl.records[k].faults, (k, slot)
    faulty_steps = [r for r in ctrl.records if r.faults]

    if faulty_steps:
        assert ctrl.safety.events, "a fault happened but nothing was logged"
        logged = {e.fault for e in ctrl.safety.events}
        assert logged <= set().union(*(r.faults for r in faulty_steps)) | {
            Fault.NON_FINITE_COMMAND}
    if ctrl.safety.mode is SafetyMode.SAFE:
        safe_at = next(i for i, r in enumerate(ctrl.records) if r.mode is SafetyMode.SAFE)
        assert all(not c.enable and np.all(c.value == 0.0) for c in device.sent[safe_at:])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), m=st.integers(1, 5),
       engage=st.sampled_from([0.0, 0.05, 0.2]), slew=st.floats(10.0, 10_000.0))
def test_the_armed_path_is_its_numpy_form(seed: int, m: int, engage: float,
                                          slew: float) -> None:
    """The armed path (compiled, qprender.kernels.safety.safety_rows) against its numpy
    form, bit for bit: the clip to ±max_force, the engage ramp, the slew limit from the
    last set-point, the clip again, over random set-points beyond the limit."""
    rng = np.random.default_rng(seed)
    dt, limit = 1e-3, 25.0
    filt = SafetyFilter(SafetyLimits(limit, max_slew=slew, engage_time=engage), m, dt)
    last = np.zeros(m)
    for periods in range(300):
        desired = rng.uniform(-40.0, 40.0, m)
        ramp = 1.0 if engage == 0 else min(1.0, periods * dt / engage)
        target = np.clip(desired, -limit, limit) * ramp
        want = np.clip(np.clip(target, last - slew * dt, last + slew * dt), -limit, limit)
        got = filt.filter(0.0, desired)
        assert got.mode is SafetyMode.ARMED
        np.testing.assert_array_equal(got.force, want)
        last = want
