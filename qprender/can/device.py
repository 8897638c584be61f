"""``CanDevice``: the finger exoskeleton on a CAN bus, behind the device interface.

- The bus is opened with ``interface``, ``channel`` and ``bitrate`` taken explicitly from
  the configuration. ``can.Bus()`` would merge the environment (``CAN_INTERFACE``, ...) and
  ``~/.canrc`` into whatever is not given, so the interface class is built directly instead.
- Values are checked finite and clamped before ``encode(strict=True)``
  (`Protocol`).
- Receives use timeouts. Rolling counters detect lost, repeated and stale frames;
  out-of-range values and wrong-length frames are counted as faults, not crashes.
- Every status bit of every node's ``STATE`` is passed on (saturated, stale, fault,
  disabled). A send that raises, a ``FAULT`` frame (even one of the wrong length), a
  ``DEVICE_HEARTBEAT`` in the fault or safe state, or no valid ``STATE`` for longer than
  ``timeout`` makes the next `read()` report ``FAULT``/``STALE``; the controller's
  safety filter reacts (docs/safety.md). Safety never relies on python-can's
  ``send_periodic``: the host heartbeat is sent by `write()` itself.
- `arm()` is the connect handshake, run right before the first control period: it
  forgets what came before, shows the host's message database (``HOST_IDENTITY``, also sent
  when the device is made), sends disabled commands with the heartbeat until every node
  has answered with its own database, the same as the host's, and with a fresh ``STATE``
  without the fault bit (the firmware clears its latch on a disabled command after a fresh
  heartbeat), and fails with a message otherwise; another database is refused at once.
- `close()` sends a final zero-force, disabled command to every node before the bus is
  shut down, and never raises for a failed send (``final_frame_sent`` says whether it went
  out).
"""

from __future__ import annotations

import importlib
import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import can
import numpy as np
from can.interfaces.slcan import slcanBus as SlcanBus

from ..device import (
    Command,
    CommandMode,
    Device,
    DeviceError,
    DeviceStatus,
    Measurement,
)
from ..kinematics import Kinematics
from .calibration import Calibration
from .protocol import (
    CounterCheck,
    DeviceState,
    FaultCode,
    FrameMode,
    Protocol,
    ProtocolError,
    RollingCounter,
)

log = logging.getLogger(__name__)

#: How long a send may wait for the driver [s]: a failed send trips the safe state, so not
#: as short as the STATE timeout (a serial write reports a timeout after a 12 ms stall of
#: the host even when its bytes went out), and well under the firmware's heartbeat timeout.
SEND_TIMEOUT = 0.03
#: A read of the receive queue while arming lasts at most this fraction of the heartbeat
#: period before the next heartbeat is due (python-can's slcan reader takes about 0.4 ms a
#: frame here, so a backlog of a second of frames took half a second to read).
DRAIN_SLICE = 0.25
#: Tries per node, and the send timeout [s], of the final disable frame.
FINAL_FRAME_TRIES = 3
FINAL_FRAME_TIMEOUT = 0.1

#: STATE status bits a node may report (the DBC's; the same values as DeviceStatus)
_STATUS_BITS = int(DeviceStatus.SENSOR_SATURATED | DeviceStatus.STALE | DeviceStatus.FAULT
                   | DeviceStatus.DISABLED)


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


def open_bus(interface: str, channel: str, bitrate: int, **options: Any) -> can.BusABC:
    """A python-can bus built from exactly these arguments (no environment, no ~/.canrc).

    Raises:
        DeviceError: an unknown interface, a driver that is not installed, or a bus that
            cannot be opened (no adapter at ``channel``, a bad option); the message says
            which.
    """
    from can.interfaces import BACKENDS

    if interface not in BACKENDS:
        raise DeviceError(f"unknown CAN interface {interface!r}; python-can knows: "
                          f"{', '.join(sorted(BACKENDS))}")
    module, cls_name = BACKENDS[interface]
    try:
        cls = getattr(importlib.import_module(module), cls_name)
    except ImportError as exc:
        raise DeviceError(f"CAN interface {interface!r} needs {exc.name!r}") from exc
    try:
        bus: can.BusABC = cls(channel=channel, bitrate=bitrate, **options)
    except (can.CanError, OSError, ValueError, TypeError) as exc:  # no adapter, a bad option
        raise DeviceError(f"cannot open CAN interface {interface!r} on {channel!r}: "
                          f"{exc}") from None
    if isinstance(bus, SlcanBus):
        _lock_port(bus, channel)
    log.info("opened python-can interface %s on %s at %d bit/s", interface, channel, bitrate)
    return bus


def _lock_port(bus: SlcanBus, channel: str) -> None:
    """Hold an exclusive lock on an SLCAN adapter's serial port for as long as the bus is
    open, so that a second host cannot open it too (two hosts commanding one device would
    break the firmware's counter check at best). python-can opens the port without
    pyserial's ``exclusive``; the lock is the same ``flock``, taken here.

    Raises:
        DeviceError: another process (or bus) holds the port; the bus is closed.
    """
    try:
        import fcntl
    except ImportError:  # not POSIX: the operating system's own port sharing rules
        return
    try:
        fcntl.flock(bus.serialPortOrig.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        bus.shutdown()
        raise DeviceError(f"the SLCAN adapter at {channel!r} is already open in another "
                          f"process (a second host?): {exc.strerror or exc}. One host per "
                          "device: stop the other one first") from None


class CanDevice(Device):
    """The exoskeleton on a CAN bus (one node per finger, node ids 1..m).

    Args:
        kinematics: the device's kinematic model (m actuators = m nodes).
        protocol: the message database.
        bus: an opened bus (see `open_bus()`).
        command_mode: force set-points or PWM duty, as the firmware runs.
        force_limit: the largest force set-point sent [N].
        timeout: no valid state for this long makes the measurement stale [s].
        heartbeat_period: period of ``HOST_HEARTBEAT`` [s].
        clock: monotonic time [s] (injected in tests).
        after_write: called after each command is sent (the in-process emulator's step).
        calibration: sensor offsets to remove from every reading.
        arm_timeout: how long `arm()` waits for every node [s], once the receive
            backlog is read.
        flush_timeout: how long `arm()` may take to read the receive backlog [s] (with
            heartbeats: the firmware is kept alive meanwhile).
    """

    kind = "can"

    def __init__(self, kinematics: Kinematics, protocol: Protocol, bus: can.BusABC,
                 command_mode: CommandMode = CommandMode.FORCE, force_limit: float = 30.0,
                 timeout: float = 0.005, heartbeat_period: float = 0.01,
                 clock: Callable[[], float] = time.monotonic,
                 after_write: Callable[[], None] | None = None,
                 calibration: Calibration | None = None, arm_timeout: float = 0.5,
                 flush_timeout: float = 5.0) -> None:
        super().__init__(kinematics, command_mode, force_limit)
        if protocol.nodes < kinematics.m:
            raise DeviceError(f"the protocol has {protocol.nodes} nodes for {kinematics.m} "
                              "actuators")
        self.protocol, self.bus, self.clock = protocol, bus, clock
        self.timeout, self.heartbeat_period = timeout, heartbeat_period
        self.after_write = after_write
        self.calibration = calibration
        self.arm_timeout, self.flush_timeout = arm_timeout, flush_timeout
        # signal positions in the compiled layouts: no dict per frame
        state, pads = protocol.layout("STATE"), protocol.layout("PADS")
        self._ix_state = tuple(state.index(n) for n in ("stroke", "force", "q_passive",
                                                        "status", "counter"))
        self._ix_pads = (pads.index("fsr_proximal"), pads.index("fsr_middle"))
        self._ix_heartbeat = protocol.layout("DEVICE_HEARTBEAT").index("state")
        self._ix_fault = protocol.layout("FAULT").index("code")
        command = protocol.layout("COMMAND")
        self._command_size = len(command.names)
        self._ix_command = tuple(command.index(n) for n in ("force_setpoint", "pwm_duty",
                                                            "mode", "enable", "counter"))
        self._heartbeat_size = len(protocol.layout("HOST_HEARTBEAT").names)
        identity = protocol.layout("DEVICE_IDENTITY")
        self._ix_identity = (identity.index("version_hash"), identity.index("layout_hash"))
        self._ix_host_counter = protocol.layout("HOST_HEARTBEAT").index("counter")
        m = kinematics.m
        self._state = [np.zeros(3) for _ in range(m)]  # stroke, force, q_passive
        self._status = [0] * m
        self._heartbeat = [DeviceState.INIT] * m
        self._pads = [np.zeros(2) for _ in range(m)]
        self._received_at: list[float | None] = [None] * m
        self._counters = [RollingCounter(16) for _ in range(m)]
        self._tx = 0
        self._next_heartbeat = -np.inf
        self.send_failed = False
        self.last_error = ""
        self.device_faults: list[tuple[int, FaultCode | int]] = []
        self.bad_frames = 0
        self.lost_frames = 0
        self.repeated_frames = 0
        self.final_frame_sent = False
        #: why the STATE stream is not trusted since the handshake ("" while it is)
        self.stream_fault = ""
        #: each node's message database as it answered (version CRC, layout CRC)
        self.device_databases: list[tuple[int, int] | None] = [None] * m
        self._identify()  # the firmware may check it before the first handshake

    def now(self) -> float:
        """The host's clock [s], the time base of every measurement."""
        return self.clock()

    def arm(self) -> None:
        """The connect handshake (see the module docstring).

        The first heartbeat goes out at once, and from then on one at least every
        ``heartbeat_period`` until the first control period: the receive backlog queued
        since the bus opened is discarded first (at once where the interface can,
        python-can's ``slcan``; otherwise read in slices of `DRAIN_SLICE` of the
        heartbeat period, a heartbeat between slices), then disabled commands are sent until
        the newest STATE of every node (the queue read to its end) came after the handshake
        began and shows no fault. A heartbeat lapse the
        firmware reports during the handshake is logged as a device fault
        (`fault`).

        Raises:
            DeviceError: the backlog did not empty, or a node did not answer or kept its
                fault latched, within ``arm_timeout``; or the link failed. The message
                names the node and what it reported.
        """
        self._next_heartbeat = -np.inf
        self._beat()  # the firmware's watchdog runs from this heartbeat on
        self._discard_backlog()
        if self.device_faults:
            self._event(f"before arming, the device had reported {self._faults_text()}")
        self.device_faults.clear()
        self.send_failed = False
        self.stream_fault = ""
        self._received_at = [None] * self.m
        self._counters = [RollingCounter(16) for _ in range(self.m)]
        self.device_databases = [None] * self.m
        disabled = Command.zero(self.command_mode, self.m, enable=False)
        start = self.clock()
        next_command = -np.inf
        while True:
            # a disabled command every half heartbeat period (every pass in lockstep, where
            # only a command moves the clock); the queue read in slices in between, a
            # heartbeat between slices
            if self.after_write is not None or self.clock() >= next_command:
                # the database shown with every handshake command: a node latches no
                # fault the handshake cannot clear (the firmware clears a latch only
                # after a HOST_IDENTITY since it)
                self._identify()
                self._write(disabled)
                next_command = self.clock() + 0.5 * self.heartbeat_period
            # only the newest state counts: the queue read to its end, a frame still in it
            # may say the firmware latched since
            emptied = self._drain(self._slice())
            self._beat()
            self._check_databases()
            waiting = [i + 1 for i in range(self.m) if not self._ready(i, start)]
            if emptied and not waiting and not self.send_failed:
                lapses = [n for n, c in self.device_faults
                          if c is FaultCode.HOST_HEARTBEAT_TIMEOUT]
                if lapses:
                    self._event("the firmware reported a host heartbeat lapse during the "
                                f"handshake (node {', '.join(map(str, lapses))}); its latch "
                                "was cleared by the handshake", fault=True)
                self.device_faults.clear()  # the latches the handshake cleared
                self._event("armed: every node answered the disabled handshake")
                return
            if self.clock() - start > self.arm_timeout:
                why = (f"sending failed ({self.last_error})" if self.send_failed else
                       ", ".join(self._node_text(i - 1) for i in waiting) if waiting else
                       "its receive queue was never read to its end (frames arrive faster "
                       "than this host reads them)")
                raise DeviceError(f"the device did not arm within {self.arm_timeout:g} s: "
                                  f"{why}")
            if emptied and self.after_write is None:
                time.sleep(0.0005)  # nothing to read yet: the firmware's answer is on its way

    def _slice(self) -> float:
        """How long one read of the receive queue may take while arming [s]."""
        return DRAIN_SLICE * self.heartbeat_period

    def _beat(self) -> None:
        """Send the host heartbeat when it is due (every ``heartbeat_period``)."""
        now = self.clock()
        if now >= self._next_heartbeat:
            heartbeat = [0.0] * self._heartbeat_size
            heartbeat[self._ix_host_counter] = self._tx % 256
            self._send("HOST_HEARTBEAT", heartbeat, 0)
            self._next_heartbeat = now + self.heartbeat_period

    def _discard_backlog(self) -> None:
        """Empty the receive queue without a heartbeat gap (see `arm()`)."""
        slcan = getattr(self.bus, "bus", self.bus)  # the bus a RecordedBus records
        if isinstance(slcan, SlcanBus):  # its reader takes one system call per byte
            try:
                slcan.flush()
            except Exception as exc:  # a serial error: the link is gone
                raise DeviceError(f"the CAN link failed while arming: {_describe(exc)}") \
                    from None
        start = self.clock()
        while not self._drain(self._slice()):
            self._beat()
            if self.clock() - start > self.flush_timeout:
                raise DeviceError("the device did not arm: its receive queue did not empty "
                                  f"within {self.flush_timeout:g} s (frames arrive faster "
                                  "than this host reads them)")
        self._beat()

    def _identify(self) -> None:
        """Show the host's message database to every node (``HOST_IDENTITY``)."""
        own = self.protocol.identity
        values = [0.0, 0.0]
        layout = self.protocol.layout("HOST_IDENTITY")
        values[layout.index("version_hash")] = own.version_hash
        values[layout.index("layout_hash")] = own.layout_hash
        self._send("HOST_IDENTITY", values, 0)

    def _check_databases(self) -> None:
        """Refuse to arm a node that answered with another message database."""
        own = self.protocol.identity
        for i, answer in enumerate(self.device_databases):
            if answer is not None and not own.matches(*answer):
                raise DeviceError(
                    f"the device's message database is not the host's: node {i + 1} has "
                    f"version {answer[0]:08x}, layout {answer[1]:08x}; the host has "
                    f"{own.describe()} from {self.protocol.path}. Load the same can.dbc on "
                    "both sides (the firmware latched database_mismatch and will not arm)")

    def _ready(self, i: int, since: float) -> bool:
        t = self._received_at[i]
        return (t is not None and t >= since and not self._status[i] & int(DeviceStatus.FAULT)
                and self._heartbeat[i] not in (DeviceState.FAULT, DeviceState.SAFE)
                and self.device_databases[i] is not None)

    def _node_text(self, i: int) -> str:
        if self._received_at[i] is None:
            return f"node {i + 1} sent no STATE"
        if self.device_databases[i] is None:
            return (f"node {i + 1} did not answer HOST_IDENTITY with its message database "
                    "(a firmware that does not check it cannot be armed)")
        faults = [str(c.name if isinstance(c, FaultCode) else c).lower()
                  for n, c in self.device_faults if n == i + 1]
        return (f"node {i + 1} reports status {self._status[i]} (heartbeat "
                f"{self._heartbeat[i].name.lower()})"
                + (f", faults: {', '.join(faults)}" if faults else ""))

    def _faults_text(self) -> str:
        return ", ".join(f"node {n}: {c.name.lower() if isinstance(c, FaultCode) else c}"
                         for n, c in self.device_faults)

    # --- the device interface ----------------------------------------------------------
    def _read(self) -> Measurement:
        emptied = self._drain(self.timeout / 2)
        now = self.clock()
        status = DeviceStatus.OK
        for bits in self._status:
            status |= DeviceStatus(bits & _STATUS_BITS)
        stale = any(t is None or not now - t <= self.timeout for t in self._received_at)
        if stale or not emptied:  # frames still queued: the newest sample is behind them
            status |= DeviceStatus.STALE
        if (self.send_failed or self.device_faults or self.stream_fault
                or any(h in (DeviceState.FAULT, DeviceState.SAFE) for h in self._heartbeat)):
            status |= DeviceStatus.FAULT
        m = self.m
        q_a = np.array([self._state[i][0] for i in range(m)])
        tau = np.array([self._state[i][1] for i in range(m)])
        q_p = np.array([self._state[i][2] for i in range(m)])
        t = max((x for x in self._received_at if x is not None), default=now)
        pads = np.concatenate(self._pads)
        if self.calibration is not None:
            q_p, tau, pads = self.calibration.apply(q_p, tau, pads)
        return Measurement(t, q_a, q_p, tau, pads, status)

    def _command_values(self, setpoint: float, duty: float, mode: FrameMode, enable: bool
                        ) -> list[float]:
        values = [0.0] * self._command_size
        f, d, md, en, ct = self._ix_command
        values[f], values[d], values[md], values[en] = setpoint, duty, int(mode), int(enable)
        values[ct] = self._tx % 16
        return values

    def _write(self, command: Command) -> None:
        self._beat()
        force = command.mode is CommandMode.FORCE
        mode = FrameMode.FORCE if force else FrameMode.PWM
        limit = self.force_limit if force else 1.0
        for i, value in enumerate(command.value.tolist()):
            v = value if math.isfinite(value) else 0.0  # the safety filter has seen it
            v = -limit if v < -limit else limit if v > limit else v
            values = self._command_values(v if force else 0.0, 0.0 if force else v, mode,
                                          command.enable)
            self._send("COMMAND", values, i + 1)
        self._tx += 1
        if self.after_write is not None:
            self.after_write()

    def _close(self) -> None:
        try:
            # the final frame is worth waiting for: a longer timeout, and up to three tries
            # per node (a repeated disabled command is harmless; a serial write can report
            # a timeout after a stall even when its bytes went out)
            sent = True
            for i in range(self.m):
                for _ in range(FINAL_FRAME_TRIES):
                    self.send_failed = False
                    self._send("COMMAND", self._command_values(0.0, 0.0, FrameMode.DISABLED,
                                                               False), i + 1,
                               timeout=FINAL_FRAME_TIMEOUT)
                    if not self.send_failed:
                        break
                sent = sent and not self.send_failed
            self.final_frame_sent = sent
            self._event("final disable frame sent to every node" if self.final_frame_sent
                        else f"final disable frame failed: {self.last_error}")
            if self.after_write is not None:
                self.after_write()
        finally:
            try:
                self.bus.shutdown()
            except Exception as exc:  # a bus that fails to shut down is already gone
                self._event(f"bus shutdown failed: {exc}")

    # --- internals -----------------------------------------------------------------------
    def _send(self, name: str, values: Sequence[float], node: int,
              timeout: float | None = None) -> None:
        frame_id, data = self.protocol.pack(name, values, node)
        try:
            self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False),
                          timeout=SEND_TIMEOUT if timeout is None else timeout)
        except Exception as exc:  # CanError, OSError, a serial error: never raised here
            self.send_failed = True  # the next read reports FAULT: the safe state follows
            self.last_error = f"{type(exc).__name__}: {exc}"

    def _drain(self, budget: float | None = None) -> bool:
        """Take in every frame waiting, for at most ``budget`` seconds on the device's clock
        (``None``: no limit; in lockstep that clock stands still, and nothing arrives while
        it does). True when the queue was found empty.

        A line the interface cannot parse (python-can's slcan raises ``ValueError`` on a
        torn line) is a bad frame; an error of the link itself is a `DeviceError`.
        """
        deadline = None if budget is None else self.clock() + budget
        while True:
            try:
                msg = self.bus.recv(timeout=0.0)
            except (ValueError, IndexError):  # a malformed line from the interface
                self.bad_frames += 1
            except Exception as exc:  # CanOperationError, a serial error: the link failed
                raise DeviceError(f"the CAN link failed: {_describe(exc)}") from None
            else:
                if msg is None:
                    return True
                self._take(msg)
            if deadline is not None and self.clock() > deadline:
                return False

    def _take(self, msg: can.Message) -> None:
        """Decode one received frame into the node's state, status, pads or faults."""
        if msg.is_error_frame or msg.is_remote_frame:
            self.bad_frames += 1
            return
        try:
            name, node, v = self.protocol.unpack(msg.arbitration_id, msg.data)
        except ProtocolError:
            self.bad_frames += 1
            name, node = self.protocol.message_of(msg.arbitration_id)
            if name == "FAULT" and 1 <= node <= self.m:  # still a fault, whatever its form
                self.device_faults.append((node, -1))
            return
        i = node - 1
        if not 0 <= i < self.m:
            return
        if name == "STATE":
            stroke, force, q_passive, status, counter = self._ix_state
            before = self._counters[i].last
            check = self._counters[i].check(int(v[counter]))
            if check in (CounterCheck.REPEATED, CounterCheck.BACKWARD):
                if check is CounterCheck.REPEATED:
                    self.repeated_frames += 1
                # a replayed frame or a second source: the stream is not trusted until the
                # next handshake, and the sample is not used
                self.stream_fault = self.stream_fault or (
                    f"node {node}: STATE counter {check.value} ({before} then "
                    f"{int(v[counter])}): a replayed frame or a second source")
                return
            if check is CounterCheck.LOST:
                self.lost_frames = sum(c.lost for c in self._counters)
            self._state[i] = np.array([v[stroke], v[force], v[q_passive]])
            self._status[i] = int(v[status])
            self._received_at[i] = self.clock()
        elif name == "PADS":
            proximal, middle = self._ix_pads
            self._pads[i] = np.array([v[proximal], v[middle]])
        elif name == "DEVICE_HEARTBEAT":
            self._heartbeat[i] = DeviceState(int(v[self._ix_heartbeat]))
        elif name == "DEVICE_IDENTITY":
            version, layout = self._ix_identity
            self.device_databases[i] = (int(v[version]), int(v[layout]))
        elif name == "FAULT":
            code = int(v[self._ix_fault])
            self.device_faults.append((node, FaultCode(code) if code in
                                       FaultCode._value2member_map_ else code))
