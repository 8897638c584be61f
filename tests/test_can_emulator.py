"""The firmware (qprender.can.emulator) as the host's counterpart on a virtual bus: its
watchdogs (a silent host, a host that never arms), the command checks (range, counter: a
second source of commands), and its latched faults reaching the host."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from qprender.can import FaultCode, Protocol
from qprender.can.device import CanDevice, open_bus
from qprender.can.emulator import Emulator
from qprender.device import Command, CommandMode, DeviceError, DeviceStatus
from qprender.sim import Simulator

from .can_pairs import DEVICE, DT, PROTOCOL, close, pair
from .helpers import command


def test_host_silence_zeroes_the_force_within_timeout_plus_one_period() -> None:
    host, emulator, sim = pair("silence", heartbeat_timeout=0.02)
    for _ in range(30):
        host.write(command("force", [5.0]))
    assert sim.truth().tau_a[0] > 4.0
    silent_from = sim.t
    while sim.t < silent_from + 0.02 + DT - 1e-12:  # the host stops; the firmware runs on
        emulator.step()
    assert emulator.faults_sent == [(1, FaultCode.HOST_HEARTBEAT_TIMEOUT)]
    assert sim._command[0] == 0.0 and not sim._enabled
    host._drain()
    assert host.device_faults and host.read().status & DeviceStatus.FAULT
    close(host, emulator)


def test_no_heartbeat_ever_means_never_armed() -> None:
    host, emulator, _ = pair("never", heartbeat_timeout=0.01)
    for _ in range(12):
        emulator.step()
    assert emulator.faults_sent == [(1, FaultCode.NEVER_ARMED)]
    close(host, emulator)


def test_out_of_range_commands_trip_the_firmware() -> None:
    host, emulator, sim = pair("range")
    host.write(command("force", [1.0]))
    rogue = open_bus("virtual", "range", 1_000_000)
    # in sequence (the host's next counter), so that the range check is what trips
    fid, data, _ = PROTOCOL.encode("COMMAND", {"mode": 2, "enable": 1, "pwm_duty": 0.5,
                                               "counter": host._tx % 16}, 1)
    rogue.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    emulator.step()  # a PWM command to a force-mode finger: out of range
    assert (1, FaultCode.COMMAND_OUT_OF_RANGE) in emulator.faults_sent
    assert sim._command[0] == 0.0
    rogue.shutdown()
    close(host, emulator)


def test_a_firmware_fault_latches_and_reaches_the_host() -> None:
    host, emulator, _ = pair("firmware-fault")
    try:
        host.arm()
        emulator.fault(1, FaultCode.SENSOR_FAULT)
        assert emulator.nodes[0].latched is FaultCode.SENSOR_FAULT
        host.write(Command.zero(CommandMode.FORCE, 1, enable=True))
        assert host.read().status & DeviceStatus.FAULT
        assert (1, FaultCode.SENSOR_FAULT) in host.device_faults
        host.arm()  # the handshake clears the latch
        assert emulator.nodes[0].latched is None
    finally:
        close(host, emulator)


def test_a_second_source_of_commands_latches_the_counter_fault() -> None:
    """A third node sends its own COMMAND frames (20 N) while the host commands: the
    firmware applies at most one of them, then latches COMMAND_COUNTER (failed first: the
    counter check was discarded and the rogue 20 N was applied every period)."""
    host, emulator, sim = pair("rogue-command")
    try:
        host.arm()
        rogue = open_bus("virtual", "rogue-command", 1_000_000)
        applied = 0
        for k in range(200):
            fid, data, _ = PROTOCOL.encode("COMMAND", {"mode": 1, "enable": 1,
                                                       "force_setpoint": 20.0,
                                                       "counter": k % 16}, 1)
            host.write(command("force", [0.0], enable=False))  # the host, latched safe
            rogue.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            emulator.step()  # a firmware period in which the rogue's frame came last
            applied += int(sim._enabled and sim._command[0] == 20.0)
        assert applied <= 1, applied
        assert (1, FaultCode.COMMAND_COUNTER) in emulator.faults_sent
        rogue.shutdown()
    finally:
        close(host, emulator)


def test_a_latch_outlasts_the_safe_hosts_disabled_frames_until_it_re_arms() -> None:
    """A rogue node that sniffs the host's counter sends the one the firmware expects next,
    enabled, after each of the host's frames, while the host, latched safe, commands zero.
    The firmware latches COMMAND_COUNTER and stays latched: the safe host's disabled frames
    do not clear it (only a re-arm, a HOST_IDENTITY since the latch, does), so the rogue's
    set-point is applied at most once (failed first: each disabled frame of the host cleared
    the latch and the next rogue frame was obeyed, in 100 of 200 periods)."""
    host, emulator, sim = pair("sniffing-rogue")
    rogue = open_bus("virtual", "sniffing-rogue", 1_000_000)
    try:
        host.arm()
        applied = 0
        for _ in range(200):
            host.write(command("force", [0.0], enable=False))  # the host, latched safe
            counter = (host._tx - 1) % 16 + 1  # the host's last, plus one
            fid, data, _ = PROTOCOL.encode("COMMAND", {"mode": 1, "enable": 1,
                                                       "force_setpoint": 20.0,
                                                       "counter": counter % 16}, 1)
            rogue.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            emulator.step()
            applied += int(sim._enabled and sim._command[0] == 20.0)
        assert applied <= 1, applied
        assert emulator.nodes[0].latched is FaultCode.COMMAND_COUNTER
        rogue.shutdown()
        host.arm()  # the host's handshake clears it
        assert emulator.nodes[0].latched is None
    finally:
        rogue.shutdown()
        close(host, emulator)


def test_a_host_on_another_database_is_refused_by_both_sides(tmp_path: Path) -> None:
    """The firmware's database has a 10× force scale: the host refuses to arm, naming both
    databases, the firmware latches DATABASE_MISMATCH, and no enabled command is applied
    (failed first: the two armed, and the finger got 10× the commanded force)."""
    text = PROTOCOL.path.read_text().replace(
        "force_setpoint : 0|16@1- (0.01,0) [-300|300]",
        "force_setpoint : 0|16@1- (0.1,0) [-3000|3000]")
    (tmp_path / "tenfold.dbc").write_text(text)
    firmware = Protocol(tmp_path / "tenfold.dbc", nodes=5)
    sim = Simulator(DEVICE, seed=0)
    emulator = Emulator(open_bus("virtual", "tenfold", 1_000_000), firmware, sim)
    host = CanDevice(DEVICE.kinematics, PROTOCOL, open_bus("virtual", "tenfold", 1_000_000),
                     CommandMode.FORCE, clock=lambda: sim.t, timeout=0.0025,
                     after_write=emulator.step)
    try:
        with pytest.raises(DeviceError, match="message database is not the host's") as err:
            host.arm()
        assert f"layout {firmware.identity.layout_hash:08x}" in str(err.value)
        assert PROTOCOL.identity.describe() in str(err.value)
        assert (1, FaultCode.DATABASE_MISMATCH) in emulator.faults_sent
        for _ in range(20):
            host.write(command("force", [2.0]))
        assert sim.truth().tau_a[0] == 0.0 and not emulator.trace.enabled
    finally:
        close(host, emulator)


def test_a_sender_that_never_showed_its_database_is_not_obeyed() -> None:
    """Heartbeats and enabled commands in sequence, but no HOST_IDENTITY: the firmware
    latches DATABASE_MISMATCH and applies nothing (failed first: obeyed at once)."""
    sim = Simulator(DEVICE, seed=0)
    emulator = Emulator(open_bus("virtual", "anonymous", 1_000_000), PROTOCOL, sim)
    sender = open_bus("virtual", "anonymous", 1_000_000)
    try:
        for k in range(30):
            for name, values, node in (
                    ("HOST_HEARTBEAT", {"counter": k % 256}, 0),
                    ("COMMAND", {"mode": 1, "enable": 1, "force_setpoint": 5.0,
                                 "counter": k % 16}, 1)):
                fid, data, _ = PROTOCOL.encode(name, values, node)
                sender.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            emulator.step()
        assert emulator.faults_sent == [(1, FaultCode.DATABASE_MISMATCH)]
        assert sim.truth().tau_a[0] == 0.0 and not emulator.trace.enabled
    finally:
        sender.shutdown()
        emulator.bus.shutdown()
