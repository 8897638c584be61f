"""CanDevice against the in-process emulator on python-can's virtual bus, and every fault
of the firmware contract. Injected clocks (the simulator's time), no wall-clock thresholds;
no virtual bus may leak out of a test."""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest

import qprender as qr
from qprender.can import FaultCode
from qprender.can.device import CanDevice, open_bus
from qprender.can.emulator import Emulator
from qprender.control import Controller, SafetyFilter, SafetyLimits, SafetyMode
from qprender.device import Command, CommandMode, DeviceStatus
from qprender.scenarios import TrajectoryTracking
from qprender.sim import Simulator

from .can_pairs import DEVICE, DT, PROTOCOL, close, drain, driven_pair, noiseless, pair
from .helpers import command


def test_closed_loop_over_can_matches_the_in_process_simulator() -> None:
    """Same scenario and strategy, sensor noise off in both (so both see the same samples):
    the pose over CAN follows the in-process run within 0.05°. The only difference is the
    DBC's quantisation (1 µm stroke, 1e-5 rad q_B, 0.01 N force)."""
    scenario = TrajectoryTracking(center=np.radians([20, 15]), amplitude=np.radians([8, 4]),
                                  period=0.5, cycles=1)

    def run(device: qr.device.Device) -> np.ndarray:
        renderer = qr.Renderer(qr.ForceSpace(0.5), [qr.ActuatorSaturation(25.0)])
        ctrl = Controller(device, renderer, scenario, DT,
                          SafetyFilter(SafetyLimits(25.0, hold_periods=3), 1, DT))
        ctrl.start()  # over CAN: the handshake, answered with the first STATE
        for _ in range(500):
            ctrl.step()
        return np.array([[r.t, *r.x] for r in ctrl.records])

    quiet = noiseless()
    host, emulator, _ = pair("loop", device=quiet)
    over_can = run(host)
    close(host, emulator)
    sim = Simulator(quiet, seed=0)
    sim.write(Command.zero(CommandMode.FORCE, 1, enable=False))  # as the handshake's period
    in_process = run(sim)
    assert np.allclose(over_can[:, 0], in_process[:, 0])
    assert np.isfinite(over_can).all()
    err = np.abs(over_can[:, 1:] - in_process[:, 1:])
    assert np.degrees(err.max()) < 0.05


def test_emulator_silence_makes_the_host_go_safe() -> None:
    host, emulator, sim = pair("mute")
    renderer = qr.Renderer(qr.ForceSpace(0.5))
    scenario = TrajectoryTracking(center=np.radians([20, 15]), amplitude=np.radians([8, 4]))
    ctrl = Controller(host, renderer, scenario, DT,
                      SafetyFilter(SafetyLimits(25.0, hold_periods=3), 1, DT))
    for _ in range(20):
        ctrl.step()
    host.after_write = lambda: sim.write(command("force", [0.0]))  # time runs, no frames
    records = [ctrl.step() for _ in range(10)]
    # record 0 still reads the last STATE sent; then the same sample comes back (fresh
    # enough), until the device itself reports STALE: no STATE for `timeout` (2.5 ms)
    first = next(i for i, r in enumerate(records) if r.faults)
    stale_bit = [bool(r.measurement is not None and r.measurement.status & DeviceStatus.STALE)
                 for r in records]
    assert first == 3 and stale_bit[:5] == [False, False, False, True, True]
    assert ctrl.safety.mode is SafetyMode.SAFE
    assert ctrl.safety.events[-1].fault.value == "stale_measurement"
    safe = next(i for i, r in enumerate(records) if r.mode is SafetyMode.SAFE)
    assert safe == first + 3  # 3 periods held (hold_periods), the 4th is the safe state
    close(host, emulator)


def test_garbage_short_and_wrong_id_frames_are_faults_not_crashes() -> None:
    host, emulator, _ = pair("garbage")
    host.write(command("force", [1.0]))
    rogue = open_bus("virtual", "garbage", 1_000_000)
    for frame in (can.Message(arbitration_id=0x180, data=b"\x01", is_extended_id=False),
                  can.Message(arbitration_id=0x7AB, data=b"\x00" * 8, is_extended_id=False),
                  can.Message(arbitration_id=0x180, data=b"\xff" * 12, is_extended_id=False)):
        rogue.send(frame)
    m = host.read()
    assert host.bad_frames == 3 and m.is_finite()
    rogue.shutdown()
    close(host, emulator)


def test_counter_gaps_and_repeats_are_detected() -> None:
    host, emulator, _ = pair("counters")
    host.write(command("force", [1.0]))
    host.read()
    rogue = open_bus("virtual", "counters", 1_000_000)
    values = {"stroke": 0.001, "force": 0.0, "q_passive": -0.01, "status": 0}
    for counter in (5, 5, 9):  # a jump, a repeat, a jump
        fid, data, _ = PROTOCOL.encode("STATE", {**values, "counter": counter}, 1)
        rogue.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    host.read()
    assert host.repeated_frames == 1 and host.lost_frames >= 3
    rogue.shutdown()
    close(host, emulator)


def test_nan_set_points_are_never_encoded() -> None:
    host, emulator, _ = pair("nan")
    sniffer = open_bus("virtual", "nan", 1_000_000)
    host.write(command("force", [np.nan]))
    frames = drain(sniffer)
    commands = [PROTOCOL.decode(f.arbitration_id, bytes(f.data)) for f in frames
                if f.arbitration_id == 0x100]
    assert commands and all(c.values["force_setpoint"] == 0.0 for c in commands)
    sniffer.shutdown()
    close(host, emulator)


class FailingBus(can.BusABC):
    def __init__(self) -> None:
        super().__init__(channel="failing")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("bus off")

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
        return None, False


def test_a_send_that_raises_leads_to_the_safe_state_within_one_period() -> None:
    t = [0.0]
    host = CanDevice(DEVICE.kinematics, PROTOCOL, FailingBus(), clock=lambda: t[0])
    renderer = qr.Renderer(qr.ForceSpace(0.5))
    scenario = TrajectoryTracking(center=np.radians([20, 15]), amplitude=np.radians([8, 4]))
    ctrl = Controller(host, renderer, scenario, DT, SafetyFilter(SafetyLimits(25.0), 1, DT))
    ctrl.step()  # the write fails
    t[0] += DT
    record = ctrl.step()  # the next period sees FAULT: safe state
    assert host.send_failed and record.mode is SafetyMode.SAFE
    host.close()


def test_close_sends_a_final_disable_frame() -> None:
    host, emulator, sim, sniffer = driven_pair("bye", 3.0)
    host.close()
    last = sniffer.recv(timeout=0.0)
    assert last is not None and last.arbitration_id == 0x100
    values = PROTOCOL.decode(last.arbitration_id, bytes(last.data)).values
    assert values["enable"] == 0 and values["mode"] == 0
    assert not sim._enabled  # the emulator applied it
    sniffer.shutdown()
    emulator.bus.shutdown()
    host.close()  # idempotent


def test_the_bus_ignores_environment_and_canrc(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / ".canrc").write_text("[default]\ninterface = socketcan\nchannel = can9\n"
                                     "receive_own_messages = True\n")
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("CAN_INTERFACE", "pcan")
    monkeypatch.setenv("CAN_CHANNEL", "PCAN_USBBUS9")
    monkeypatch.setenv("CAN_BITRATE", "125000")
    bus = open_bus("virtual", "explicit", 1_000_000)
    try:
        assert type(bus).__name__ == "VirtualBus"
        assert bus.channel_info.endswith("explicit") or "explicit" in str(bus.channel_info)
        assert bus.receive_own_messages is False
    finally:
        bus.shutdown()


def test_estop_sends_zero_force_and_disable_then_closes() -> None:
    host, emulator, sim, sniffer = driven_pair("estop", 4.0)
    host.estop()
    frames = [PROTOCOL.decode(m.arbitration_id, bytes(m.data)) for m in drain(sniffer)]
    commands = [f for f in frames if f.name == "COMMAND"]
    assert commands and all(c.values["enable"] == 0 for c in commands)
    assert commands[0].values["force_setpoint"] == 0.0
    assert host.closed and not sim._enabled
    host.estop()  # idempotent
    sniffer.shutdown()
    emulator.bus.shutdown()


def test_shutdown_with_frames_in_flight() -> None:
    """The emulator keeps sending while the host stops reading, then the host closes: no
    crash, and the final disable frame still goes out."""
    host, emulator, sim = pair("inflight")
    for _ in range(5):
        host.write(command("force", [2.0]))
    for _ in range(50):
        emulator.step()  # frames pile up on the host side
    host.close()
    emulator.step()
    assert not sim._enabled
    emulator.bus.shutdown()


def send_state(bus: can.BusABC, status: int, counter: int, node: int = 1) -> None:
    values = {"stroke": 0.001, "force": 0.0, "q_passive": -0.01, "status": status,
              "counter": counter}
    fid, data, _ = PROTOCOL.encode("STATE", values, node)
    bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))


@pytest.mark.parametrize("bits", [1, 2, 4, 8, 2 | 8])
def test_every_state_status_bit_reaches_the_measurement(bits: int) -> None:
    host, emulator, _ = pair(f"bits{bits}")
    host.arm()
    rogue = open_bus("virtual", f"bits{bits}", 1_000_000)
    send_state(rogue, bits, (host._counters[0].last or 0) + 1)
    status = host.read().status
    assert int(status) & bits == bits
    rogue.shutdown()
    close(host, emulator)


def test_a_fault_frame_of_the_wrong_length_is_still_a_fault() -> None:
    host, emulator, _ = pair("shortfault")
    host.arm()
    assert not host.read().status & DeviceStatus.FAULT
    rogue = open_bus("virtual", "shortfault", 1_000_000)
    rogue.send(can.Message(arbitration_id=PROTOCOL.frame_id("FAULT", 1), data=b"\x01",
                           is_extended_id=False))
    assert host.read().status & DeviceStatus.FAULT and host.bad_frames == 1
    rogue.shutdown()
    close(host, emulator)


@pytest.mark.parametrize("state", [3, 4])
def test_a_device_heartbeat_in_fault_or_safe_is_a_fault(state: int) -> None:
    host, emulator, _ = pair(f"hb{state}")
    host.arm()
    rogue = open_bus("virtual", f"hb{state}", 1_000_000)
    fid, data, _ = PROTOCOL.encode("DEVICE_HEARTBEAT", {"state": state, "counter": 0}, 1)
    rogue.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    assert host.read().status & DeviceStatus.FAULT
    rogue.shutdown()
    close(host, emulator)


def test_arming_after_a_long_start_up_clears_the_firmware_latch() -> None:
    """The firmware latched NEVER_ARMED (then the host took 300 ms to build its loop):
    arm() clears it, and the loop's first periods are enabled, not a safe state."""
    host, emulator, sim = pair("late", heartbeat_timeout=0.05)
    host.write(Command.zero(CommandMode.FORCE, 1, enable=False))  # an early hello
    for _ in range(300):
        emulator.step()  # the host is busy: no heartbeat
    assert (1, FaultCode.HOST_HEARTBEAT_TIMEOUT) in emulator.faults_sent
    renderer = qr.Renderer(qr.ForceSpace(0.5), [qr.ActuatorSaturation(25.0)])
    scenario = TrajectoryTracking(center=np.radians([20, 15]), amplitude=np.radians([8, 4]))
    ctrl = Controller(host, renderer, scenario, DT, SafetyFilter(SafetyLimits(25.0), 1, DT))
    ctrl.start()
    records = [ctrl.step() for _ in range(50)]
    assert all(r.mode is SafetyMode.ARMED for r in records), [r.faults for r in records if r.faults]
    assert sim._enabled and all(n.latched is None for n in emulator.nodes)
    assert any("armed" in e.what for e in host.events)
    close(host, emulator)


def test_arming_a_silent_device_fails_with_a_message() -> None:
    t = [0.0]

    def tick() -> float:
        t[0] += 0.01
        return t[0]

    bus = open_bus("virtual", "nobody", 1_000_000)
    host = CanDevice(DEVICE.kinematics, PROTOCOL, bus, clock=tick, arm_timeout=0.1,
                     after_write=lambda: None)
    with pytest.raises(qr.device.DeviceError, match=r"did not arm.*node 1 sent no STATE"):
        host.arm()
    host.close()


class OSErrorBus(FailingBus):
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise OSError(105, "No buffer space available")


def test_close_never_raises_for_a_failed_final_frame() -> None:
    host = CanDevice(DEVICE.kinematics, PROTOCOL, OSErrorBus(), clock=lambda: 0.0)
    host.write(command("force", [1.0]))  # does not raise either
    assert host.send_failed and "No buffer space" in host.last_error
    host.close()
    assert host.closed and not host.final_frame_sent
    assert "final disable frame failed" in host.events[-1].what


def test_a_bus_that_cannot_open_is_a_device_error_naming_it(tmp_path: Path) -> None:
    with pytest.raises(qr.device.DeviceError, match=r"cannot open CAN interface 'slcan'"):
        open_bus("slcan", str(tmp_path / "no-such-tty"), 1_000_000, sleep_after_open=0)


class SteppedClock:
    """The one clock of a host and its firmware: the firmware runs a period each time the
    clock passes one (as its own process would), whatever the host is doing."""

    def __init__(self, emulator: Emulator, period: float) -> None:
        self.t, self.period, self.emulator = 0.0, period, emulator
        self._next = period

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        end = self.t + dt
        while end >= self._next:  # each period runs at its own time
            self.t = self._next
            self.emulator.step()
            self._next += self.period
        self.t = end


class SlowReader(can.BusABC):
    """The host's side of a link whose reader is slow, as python-can's slcan interface is
    (one byte per system call: 0.4 ms a frame here, 0.8 ms on a loaded machine): every read
    costs ``cost`` on the shared clock. Records when each host heartbeat went out."""

    def __init__(self, inner: can.BusABC, clock: SteppedClock, cost: float) -> None:
        self.inner, self.clock, self.cost = inner, clock, cost
        self.heartbeats: list[float] = []
        super().__init__(channel="slow")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == PROTOCOL.frame_id("HOST_HEARTBEAT"):
            self.heartbeats.append(self.clock.t)
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self.clock.advance(self.cost)
        return self.inner.recv(timeout=0.0), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


def stepped_pair(name: str, reader: type[SlowReader], cost: float
                 ) -> tuple[CanDevice, Emulator, SteppedClock]:
    """A host on a ``reader`` bus and the bench's 200 Hz firmware, on one stepped clock."""
    period = 5e-3
    sim = Simulator(DEVICE, dt=period, seed=0)
    emulator = Emulator(open_bus("virtual", name, 1_000_000), PROTOCOL, sim,
                        heartbeat_timeout=0.05)
    clock = SteppedClock(emulator, period)
    emulator.clock, emulator.started = clock, 0.0
    host_bus = reader(open_bus("virtual", name, 1_000_000), clock, cost)
    host = CanDevice(DEVICE.kinematics, PROTOCOL, host_bus, clock=clock, timeout=0.015)
    return host, emulator, clock


@pytest.mark.parametrize("cost", [0.4e-3, 0.8e-3])
def test_arming_after_a_backlog_keeps_the_heartbeat_and_arms(cost: float) -> None:
    """A second of frames queued since the bus opened (the host built its loop meanwhile),
    read slowly: from the first heartbeat on, heartbeats are never more than a heartbeat
    period (plus one read slice) apart, the firmware never sees a lapse, and the device
    arms. On the main of 2026-12-18 the backlog was read in one go after the first
    heartbeat: a 160 ms gap, a latched host_heartbeat_timeout (failed first, at 0.8 ms)."""
    host, emulator, clock = stepped_pair(f"backlog{cost}", SlowReader, cost)
    host_bus = host.bus
    assert isinstance(host_bus, SlowReader)
    try:
        clock.advance(1.0)  # the host is busy: a second of STATE, PADS and heartbeats
        assert emulator.faults_sent == [(1, FaultCode.NEVER_ARMED)]
        host.arm()
        beats = np.array(host_bus.heartbeats)
        assert len(beats) >= 2
        gaps = np.diff(np.append(beats, clock.t))  # up to the end of the handshake
        assert gaps.max() <= host.heartbeat_period + host._slice() + cost + 1e-12, gaps.max()
        assert (1, FaultCode.HOST_HEARTBEAT_TIMEOUT) not in emulator.faults_sent
        assert not any(e.fault for e in host.events)
        assert emulator.nodes[0].latched is None
    finally:
        close(host, emulator)


def test_a_heartbeat_lapse_during_the_handshake_is_a_logged_device_fault() -> None:
    """The host stalls inside the handshake (60 ms, beyond the firmware's 50 ms): the
    firmware's lapse is reported on the host as a device fault event, and the handshake
    clears the latch (failed first: the lapse was cleared silently)."""
    stalled = [False]

    class StallOnce(SlowReader):
        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            super().send(msg, timeout)
            if msg.arbitration_id == PROTOCOL.frame_id("COMMAND", 1) and not stalled[0]:
                stalled[0] = True
                self.clock.advance(0.06)  # the host process stopped right after a command

    host, emulator, _ = stepped_pair("lapse", StallOnce, 1e-4)
    try:
        host.arm()
        assert (1, FaultCode.HOST_HEARTBEAT_TIMEOUT) in emulator.faults_sent
        faults = [e.what for e in host.events if e.fault]
        assert faults and "heartbeat lapse during the handshake" in faults[0]
        assert emulator.nodes[0].latched is None
    finally:
        close(host, emulator)


class GarbledBus(FailingBus):
    """An interface whose parser meets a torn line, then a working queue of frames."""

    def __init__(self, inner: can.BusABC) -> None:
        super().__init__()
        self.inner, self.torn = inner, 2

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.torn:
            self.torn -= 1
            raise ValueError("invalid literal for int() with base 10: 't'")  # slcan's
        return self.inner.recv(timeout=0.0), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


def test_a_torn_line_from_the_interface_is_a_bad_frame_not_a_crash() -> None:
    """python-can's slcan parser raises ValueError on a torn line: counted as a bad frame,
    the host goes on (failed first: the ValueError ended `qprender run` in a traceback)."""
    sim = Simulator(DEVICE, seed=0)
    device_bus = open_bus("virtual", "torn", 1_000_000)
    emulator = Emulator(device_bus, PROTOCOL, sim)
    host = CanDevice(DEVICE.kinematics, PROTOCOL,
                     GarbledBus(open_bus("virtual", "torn", 1_000_000)),
                     clock=lambda: sim.t, timeout=0.0025, after_write=emulator.step)
    try:
        host.arm()
        assert host.bad_frames == 2
        host.write(command("force", [1.0]))
        assert not host.read().status & DeviceStatus.FAULT
    finally:
        close(host, emulator)


class LinkErrorBus(FailingBus):
    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        raise can.CanOperationError("Could not read from serial device")


def test_a_link_lost_while_arming_is_a_device_error() -> None:
    """A read error of the interface while arming (the adapter unplugged) is a
    DeviceError naming it (failed first: python-can's CanOperationError escaped)."""
    host = CanDevice(DEVICE.kinematics, PROTOCOL, LinkErrorBus(), clock=lambda: 0.0)
    with pytest.raises(qr.device.DeviceError, match=r"CAN link failed.*serial device"):
        host.arm()
    host.close()


def test_replayed_state_frames_are_a_fault_not_fresh_samples() -> None:
    """A node replays the device's STATE frames 200 ms late (40 frames at 200 Hz) between
    the fresh ones: the host's counter check sees the stream step back and reports a device
    fault, and no replayed sample is used (failed first: 200 of 200 steps ran on the
    replayed data, the counter anomalies only counted)."""
    host, emulator, _ = pair("replay")
    try:
        host.arm()
        sniffer = open_bus("virtual", "replay", 1_000_000)
        recorded = []
        for _ in range(60):
            host.write(command("force", [1.0]))
            recorded += [m for m in drain(sniffer)
                         if PROTOCOL.message_of(m.arbitration_id)[0] == "STATE"]
            assert not host.read().status & DeviceStatus.FAULT
        rogue = open_bus("virtual", "replay", 1_000_000)
        faulted = 0
        for k in range(20):
            rogue.send(recorded[k])  # 40+ frames old
            host.write(command("force", [1.0]))
            faulted += bool(host.read().status & DeviceStatus.FAULT)
        assert faulted >= 19 and "STATE counter" in host.stream_fault
        sniffer.shutdown()
        rogue.shutdown()
    finally:
        close(host, emulator)


def test_a_second_host_cannot_open_the_same_slcan_port(tmp_path: Path) -> None:
    """The first host holds the adapter's port: a second one (another process, or another
    bus in this one) is refused, naming the port, and gets it once the first has closed it
    (failed first: both opened it, and both would have commanded the device)."""
    import subprocess
    import sys

    from qprender.can.slcan_peer import PseudoTerminal
    from qprender.device import DeviceError

    with PseudoTerminal(tmp_path / "slcan") as pty:
        first = open_bus("slcan", str(pty.link), 1_000_000, sleep_after_open=0)
        try:
            with pytest.raises(DeviceError, match="already open in another process"):
                open_bus("slcan", str(pty.link), 1_000_000, sleep_after_open=0)
            code = ("from qprender.can.device import open_bus\n"
                    f"open_bus('slcan', {str(pty.link)!r}, 1_000_000, sleep_after_open=0)")
            other = subprocess.run([sys.executable, "-c", code], capture_output=True,
                                   text=True, timeout=60)
            assert other.returncode != 0 and "already open" in other.stderr, other.stderr
        finally:
            first.shutdown()
        again = open_bus("slcan", str(pty.link), 1_000_000, sleep_after_open=0)
        again.shutdown()
