"""The firmware (qprender.can.emulator) as the host's counterpart on a virtual bus: its
watchdogs (a silent host, a host that never arms), the command checks (range, counter: a
second source of commands), and its latched faults reaching the host."""

from __future__ import annotations

import can

from qprender.can import FaultCode
from qprender.can.device import open_bus
from qprender.device import Command, CommandMode, DeviceStatus

from .can_pairs import DT, PROTOCOL, close, pair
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
