"""Observers as python-can has them (qprender.control.listener): a controller pushes every
step record and every event, as it happens, to each listener; a listener that raises, in any
of its methods, is dropped and trips the safe state; ``stop`` reaches every listener once."""

from __future__ import annotations

import numpy as np
import pytest

import qprender as qr
from qprender.control import Controller, Fault, SafetyFilter, SafetyLimits, SafetyMode
from qprender.control.controller import StepRecord
from qprender.control.listener import Listener, LoopEvent, OnStep, StepListener, as_listener
from qprender.control.safety import SafetyEvent
from qprender.device import Command, CommandMode, Device, DeviceEvent, Measurement
from qprender.errors import ConfigurationError
from qprender.scenarios import VirtualGrasp
from qprender.sim import Simulator

from .helpers import FINGER_FILE

DT = 1e-3


class Recorder(Listener):
    """Everything it is handed, in order, as ("step", record) or ("event", event)."""

    def __init__(self, fail_on: str = "") -> None:
        self.seen: list[tuple[str, StepRecord | LoopEvent]] = []
        self.stopped = 0
        self.fail_on = fail_on

    def on_step(self, record: StepRecord) -> None:
        self.seen.append(("step", record))
        if self.fail_on == "step":
            raise RuntimeError("on_step failed")

    def on_event(self, event: LoopEvent) -> None:
        self.seen.append(("event", event))
        if self.fail_on == "event":
            raise RuntimeError("on_event failed")

    def stop(self) -> None:
        self.stopped += 1
        if self.fail_on == "stop":
            raise RuntimeError("stop failed")


def controller(*listeners: object, limits: SafetyLimits | None = None) -> Controller:
    sim = Simulator(FINGER_FILE, seed=0)
    safety = None if limits is None else SafetyFilter(limits, 1, DT)
    return Controller(sim, qr.Renderer(qr.ForceSpace(0.5)), VirtualGrasp(), DT, safety,
                      listeners=listeners)  # type: ignore[arg-type]


def test_a_safety_event_is_pushed_in_the_step_that_logs_it_before_its_record() -> None:
    """Pushed, not pulled: the event reaches the listener during the step whose filter
    logged it, right before that step's record (failed first: events were only in
    ``safety.events``, read by ``qprender run`` between steps)."""
    recorder = Recorder()
    ctrl = controller(recorder)
    ctrl.start()
    ctrl.step()
    record = ctrl.step(deadline_misses=10)  # 10 misses in a row: the safe state at once
    kinds = [kind for kind, _ in recorder.seen]
    assert kinds == ["step", "event", "step"]
    event = recorder.seen[1][1]
    assert isinstance(event, SafetyEvent) and event.fault is Fault.DEADLINE_MISSES
    assert event.t == record.t and record.mode is SafetyMode.SAFE
    assert ctrl.safety.events == [event]


def test_device_events_are_pushed_as_they_happen() -> None:
    """What a device does outside the steps (here: one event the device records) reaches
    the listeners at once, and stays in ``device.events``."""
    recorder = Recorder()
    ctrl = controller(recorder)
    ctrl.device._event("a handshake", fault=True)
    assert recorder.seen == [("event", DeviceEvent(ctrl.device.now(), "a handshake", True))]
    assert ctrl.device.events == [recorder.seen[0][1]]


@pytest.mark.parametrize("method", ["step", "event"])
def test_a_listener_that_raises_is_dropped_and_trips_the_safe_state(method: str) -> None:
    """A listener failing in on_step or in on_event: the step returns; the listener is not
    called again; the next step trips ``listener_error`` naming it; the other listeners go
    on being called."""
    broken, healthy = Recorder(fail_on=method), Recorder()
    ctrl = controller(broken, healthy)
    ctrl.start()
    ctrl.step()
    if method == "event":
        ctrl.device._event("the handshake")
    tripped = ctrl.step()
    assert Fault.LISTENER_ERROR in tripped.faults and tripped.mode is SafetyMode.SAFE
    assert not tripped.command.enable and np.all(tripped.command.value == 0.0)
    assert f"on_{method} failed" in tripped.detail and "Recorder" in tripped.detail
    seen = len(broken.seen)
    ctrl.step()
    assert len(broken.seen) == seen and ctrl.listeners == [healthy]
    assert [k for k, _ in healthy.seen].count("step") == 3


def test_stop_reaches_every_listener_once_even_past_one_that_raises() -> None:
    first, second = Recorder(fail_on="stop"), Recorder()
    ctrl = controller(first, second)
    ctrl.stop_listeners()
    ctrl.stop_listeners()
    assert (first.stopped, second.stopped) == (1, 1) and ctrl.listeners == []


def test_a_plain_callable_is_a_listener_of_the_records_and_a_listener_is_callable() -> None:
    seen: list[StepRecord] = []
    ctrl = controller(seen.append)
    wrapped = ctrl.listeners[0]
    assert isinstance(wrapped, OnStep) and isinstance(wrapped, StepListener)
    ctrl.start()
    record = ctrl.step()
    assert seen == [record]
    recorder = Recorder()
    recorder(record)  # as python-can's Listener is a callable of messages
    assert recorder.seen == [("step", record)]
    assert as_listener(recorder) is recorder


def test_anything_else_is_refused_with_what_a_listener_is() -> None:
    with pytest.raises(TypeError, match="on_step/on_event/stop"):
        as_listener(42)  # type: ignore[arg-type]


def test_the_default_safety_limit_is_the_devices_force_limit() -> None:
    """``Device.force_limit`` (the actuators' rating) is the default safety limit (before, a
    device without the attribute got 1000 N through a getattr)."""
    ctrl = controller()
    assert ctrl.safety.limits.max_force == ctrl.device.force_limit == 30.0


@pytest.mark.parametrize("limit", [0.0, -1.0, float("nan"), float("inf")])
def test_a_device_with_no_finite_positive_force_limit_is_refused(limit: float) -> None:
    class Bare(Device):
        def _read(self) -> Measurement:
            raise NotImplementedError

        def _write(self, command: Command) -> None:
            raise NotImplementedError

    kinematics = Simulator(FINGER_FILE, seed=0).kinematics
    with pytest.raises(ConfigurationError, match=r"device\.force_limit"):
        Bare(kinematics, CommandMode.FORCE, limit)
