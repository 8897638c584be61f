"""The device interface (qprender.device): the checks every backend inherits (a closed device
refuses to work, close and estop run once, a command of the wrong mode or size is refused
naming the field, the force limit is finite and positive), events pushed as they happen,
and the measurement's helpers."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import qprender as qr
from qprender.device import (
    Command,
    CommandMode,
    Device,
    DeviceError,
    DeviceEvent,
    DeviceStatus,
    Measurement,
)
from qprender.sim import Simulator

from .helpers import DEVICES, command

FINGER = qr.load_device(DEVICES / "index_finger" / "device.yaml")


def test_the_simulator_keeps_the_contract_it_inherits() -> None:
    sim = Simulator(FINGER)
    with sim:
        assert isinstance(sim.read().t, float)
        with pytest.raises(qr.ConfigurationError, match="force commands"):
            sim.write(command("pwm", [0.1]))
        with pytest.raises(qr.ConfigurationError, match="needs 1 values"):
            sim.write(command("force", [0.1, 0.2]))
    assert sim.closed
    sim.close()  # idempotent
    with pytest.raises(DeviceError, match="closed"):
        sim.read()


class Memory(Device):
    """The smallest backend: it keeps what it was sent and reads back a fixed sample."""

    kind = "memory"

    def __init__(self, force_limit: float = 10.0) -> None:
        super().__init__(FINGER.kinematics, CommandMode.FORCE, force_limit)
        self.sent: list[Command] = []
        self.closes = 0

    def _read(self) -> Measurement:
        return Measurement(0.0, np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(2))

    def _write(self, command: Command) -> None:
        self.sent.append(command)

    def _close(self) -> None:
        self.closes += 1


@pytest.mark.parametrize("limit", [0.0, -1.0, float("nan"), float("inf")])
def test_a_force_limit_that_is_not_finite_and_positive_is_refused(limit: float) -> None:
    with pytest.raises(qr.ConfigurationError, match=r"device\.force_limit: must be finite") as err:
        Memory(limit)
    assert err.value.field == "device.force_limit"


def test_close_and_estop_run_once_and_estop_sends_zero_force_disabled_first() -> None:
    device = Memory()
    device.write(Command(CommandMode.FORCE, np.array([3.0])))
    device.estop()
    assert device.closed and device.closes == 1
    last = device.sent[-1]
    assert not last.enable and np.array_equal(last.value, [0.0])
    device.estop()  # after close: nothing sent, nothing raised
    device.close()
    assert device.closes == 1 and len(device.sent) == 2
    with pytest.raises(DeviceError, match="Memory is closed"):
        device.write(Command.zero(CommandMode.FORCE, 1))


def test_a_context_manager_closes_the_device_even_on_an_error() -> None:
    device = Memory()
    with pytest.raises(RuntimeError), device:
        raise RuntimeError("inside")
    assert device.closed and device.closes == 1


def test_events_are_recorded_and_pushed_to_every_subscriber_as_they_happen() -> None:
    device = Memory()
    seen: list[tuple[str, DeviceEvent]] = []
    device.subscribe(lambda e: seen.append(("a", e)))
    device._event("armed")
    device.subscribe(lambda e: seen.append(("b", e)))
    device._event("heartbeat lapse", fault=True)
    assert [(who, e.what, e.fault) for who, e in seen] == [
        ("a", "armed", False), ("a", "heartbeat lapse", True), ("b", "heartbeat lapse", True)]
    assert device.events == [e for who, e in seen if who == "a"]


def test_a_measurement_puts_the_actuated_joints_first_and_checks_every_reading() -> None:
    meas = Measurement(0.5, np.array([0.01]), np.array([0.2, 0.3]), np.array([1.0]),
                       np.zeros(2))
    assert np.array_equal(meas.q, [0.01, 0.2, 0.3]) and meas.is_finite()
    for field in ("q_a", "q_p", "tau_a", "pad_forces"):
        bad = dataclasses.replace(meas, **{field: np.full_like(getattr(meas, field), np.inf)})
        assert not bad.is_finite(), field
    assert not dataclasses.replace(meas, t=float("nan")).is_finite()
    assert DeviceStatus.OK == 0 and not DeviceStatus.OK  # OK is no bit set


def test_the_zero_command_is_zero_in_either_mode() -> None:
    for mode in CommandMode:
        zero = Command.zero(mode, 3, enable=False)
        assert zero.mode is mode and np.array_equal(zero.value, np.zeros(3)) and not zero.enable
