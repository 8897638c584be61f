"""The device emulator: the simulator behind the CAN protocol, on the device side of a bus.

It implements the firmware contract of docs/can-protocol.md: every command is range-checked
and its rolling counter checked (a repeat, a step back or a gap of more than
`MAX_GAP` frames latches ``COMMAND_COUNTER``: a second source or a replay);
no host heartbeat for longer than ``heartbeat_timeout`` (also before the first heartbeat
ever arrives) means zero force, actuator disabled, and a ``FAULT`` frame that says why; the
safe state is latched until the host re-arms: its handshake shows the database again
(``HOST_IDENTITY`` since the latch), then a disabled command after a fresh heartbeat clears
it (the disabled frames of a host that stays safe do not: a second source's next enabled
frame would then be obeyed).
The host shows its message database in ``HOST_IDENTITY``; the firmware answers with its own
(``DEVICE_IDENTITY``), latches ``DATABASE_MISMATCH`` when the two differ, and neither arms
nor applies an enabled command until a host has shown the firmware's own database.

`Emulator.step()` is one period of the firmware: take the frames that arrived, apply
the command, advance the simulator by one period, send ``STATE`` and ``PADS`` (and the
heartbeat every ``heartbeat_period``). Its clock is the simulator's, so a run is
deterministic: in-process it is stepped right after each host command (lockstep), and on
real interfaces `serve()` paces it (``qprender emulate``, the bench soak).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import can
import numpy as np

from ..control.runner import Clock
from ..device import Command, CommandMode, DeviceStatus
from ..sim import Simulator
from .protocol import (
    CounterCheck,
    DeviceState,
    FaultCode,
    FrameMode,
    Protocol,
    ProtocolError,
    RollingCounter,
)

#: COMMAND frames one gap of the counter may skip (lost on the bus) before the firmware
#: takes the sequence as broken (FAULT 3): a second source or a replay.
MAX_GAP = 2
#: How many enabled commands `CommandTrace` keeps from the first one on.
EARLY_COMMANDS = 2000


@dataclass
class CommandTrace:
    """What the firmware saw of the host's commands, in bounded memory (for the bench's
    report). Times are on the emulator's clock [s].

    Attributes:
        commands: COMMAND frames applied.
        enabled: those with ``enable`` set.
        first_enabled_at: when the first enabled command came.
        max_abs: the largest enabled set-point.
        last: (t, node, enable, value) of the last command.
        early: (t − first_enabled_at, node, value) of the first EARLY_COMMANDS enabled
            commands.
        fault_times: (t, node, code) of every latched fault.
    """

    commands: int = 0
    enabled: int = 0
    first_enabled_at: float | None = None
    max_abs: float = 0.0
    last: tuple[float, int, bool, float] | None = None
    early: list[tuple[float, int, float]] = field(default_factory=list)
    fault_times: list[tuple[float, int, str]] = field(default_factory=list)

    def command(self, t: float, node: int, enable: bool, value: float) -> None:
        self.commands += 1
        self.last = (t, node, enable, value)
        if not enable:
            return
        self.enabled += 1
        self.max_abs = max(self.max_abs, abs(value))
        if self.first_enabled_at is None:
            self.first_enabled_at = t
        if len(self.early) < EARLY_COMMANDS:
            self.early.append((t - self.first_enabled_at, node, value))


@dataclass
class _Node:
    """What the firmware of one finger keeps."""

    command: float = 0.0
    mode: FrameMode = FrameMode.DISABLED
    enable: bool = False
    counter: RollingCounter = field(default_factory=lambda: RollingCounter(16))
    latched: FaultCode | None = None
    tx: int = 0
    lost_before: int = 0  # the counter's lost frames up to the last accepted command
    rearming: bool = False  # a matching HOST_IDENTITY came since the latch


class Emulator:
    """The firmware of every finger on one bus, over a `Simulator`.

    Args:
        bus: the device side of the bus (a python-can ``BusABC``).
        protocol: the message database.
        simulator: the simulated hand or finger (one node per actuator).
        heartbeat_timeout: host silence that trips the safe state [s].
        heartbeat_period: period of ``DEVICE_HEARTBEAT`` [s].
        clock: the firmware's clock [s] (default: the simulator's time, for lockstep; a
            device process of its own passes ``time.monotonic``).
    """

    def __init__(self, bus: can.BusABC, protocol: Protocol, simulator: Simulator,
                 heartbeat_timeout: float = 0.05, heartbeat_period: float = 0.01,
                 clock: Callable[[], float] | None = None) -> None:
        self.bus, self.protocol, self.sim = bus, protocol, simulator
        self.clock: Callable[[], float] = clock or simulator.now
        self.heartbeat_timeout, self.heartbeat_period = heartbeat_timeout, heartbeat_period
        self.nodes = [_Node() for _ in range(simulator.m)]
        self.last_heartbeat: float | None = None
        #: whether the host showed this firmware's message database (None: not yet)
        self.host_database: bool | None = None
        self.faults_sent: list[tuple[int, FaultCode]] = []
        self.frames_rejected = 0
        self.trace = CommandTrace()
        self.periods = 0
        self._next_heartbeat = -float("inf")
        self.started = self.clock()

    # --- one period ------------------------------------------------------------------
    def step(self) -> None:
        """Receive, apply the contract, advance the simulator one period, send the state."""
        now = self.clock()
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self._receive(msg, now)
        silent_since = self.last_heartbeat if self.last_heartbeat is not None else self.started
        if now - silent_since > self.heartbeat_timeout:
            code = (FaultCode.HOST_HEARTBEAT_TIMEOUT if self.last_heartbeat is not None
                    else FaultCode.NEVER_ARMED)
            for i in range(len(self.nodes)):
                self._latch(i, code)
        values = np.zeros(self.sim.m)
        enable = np.zeros(self.sim.m, dtype=bool)
        for i, node in enumerate(self.nodes):
            if node.latched is None and node.enable and node.mode is not FrameMode.DISABLED:
                values[i], enable[i] = node.command, True
        mode = self.sim.command_mode
        self.sim.write(Command(mode, np.where(enable, values, 0.0), bool(enable.any())))
        self._send_state()
        self.periods += 1

    def fault(self, node: int, code: FaultCode) -> None:
        """Latch ``code`` on ``node`` (1-based) as the firmware does on an internal fault:
        zero force, disabled, a ``FAULT`` frame, until the host re-arms."""
        self._latch(node - 1, code)

    def _receive(self, msg: can.Message, now: float) -> None:
        try:
            decoded = self.protocol.decode(msg.arbitration_id, msg.data)
        except ProtocolError:
            self.frames_rejected += 1
            return
        if decoded.name == "HOST_HEARTBEAT":
            self.last_heartbeat = now
            return
        if decoded.name == "HOST_IDENTITY":
            self._identify(decoded.values)
            return
        if decoded.name != "COMMAND":
            return
        i = decoded.node - 1
        node, v = self.nodes[i], decoded.values
        if node.latched is not None:  # a re-arming host counts afresh
            node.counter = RollingCounter(16)
        check = node.counter.check(int(v["counter"]))
        if check in (CounterCheck.REPEATED, CounterCheck.BACKWARD) or (
                check is CounterCheck.LOST and node.counter.lost > node.lost_before + MAX_GAP):
            # a command out of sequence: a second source, or a replay; nothing is applied
            self.trace.command(now, i + 1, False, 0.0)
            self._latch(i, FaultCode.COMMAND_COUNTER)
            return
        node.lost_before = node.counter.lost
        mode, enable = FrameMode(int(v["mode"])), bool(v["enable"])
        expected = FrameMode.FORCE if self.sim.command_mode is CommandMode.FORCE else FrameMode.PWM
        if mode not in (FrameMode.DISABLED, expected):
            self._latch(i, FaultCode.COMMAND_OUT_OF_RANGE)
            return
        if enable and node.latched is None and self.host_database is not True:
            self._latch(i, FaultCode.DATABASE_MISMATCH)  # a host that never showed it
        if node.latched is not None:
            # re-arm: a disable after a fresh heartbeat clears the latch, once the host's
            # handshake has shown this firmware's database since the latch
            fresh = self.last_heartbeat is not None and now - self.last_heartbeat <= \
                self.heartbeat_timeout
            if not enable and fresh and self.host_database and node.rearming:
                node.latched, node.rearming = None, False
            node.enable = False
            self.trace.command(now, i + 1, False, 0.0)  # what was applied: nothing
            return
        node.mode, node.enable = mode, enable
        node.command = v["force_setpoint"] if mode is FrameMode.FORCE else v["pwm_duty"]
        self.trace.command(now, i + 1, enable and mode is not FrameMode.DISABLED, node.command)
        limit = self.sim.force_limit if mode is FrameMode.FORCE else 1.0
        if abs(node.command) > limit:
            self._latch(i, FaultCode.COMMAND_OUT_OF_RANGE)

    def _identify(self, values: dict[str, float]) -> None:
        """A host showed its database: compare, answer with this firmware's on every node,
        and latch every node on a mismatch."""
        own = self.protocol.identity
        self.host_database = own.matches(values["version_hash"], values["layout_hash"])
        for i, node in enumerate(self.nodes):
            if not self.host_database:
                self._latch(i, FaultCode.DATABASE_MISMATCH)
            node.rearming = self.host_database and node.latched is not None
            self._send("DEVICE_IDENTITY", {"version_hash": own.version_hash,
                                           "layout_hash": own.layout_hash}, i + 1)

    def _latch(self, i: int, code: FaultCode) -> None:
        node = self.nodes[i]
        if node.latched is None:
            node.latched, node.enable, node.command = code, False, 0.0
            node.rearming = False
            self.faults_sent.append((i + 1, code))
            self.trace.fault_times.append((self.clock(), i + 1, code.name.lower()))
            self._send("FAULT", {"code": int(code), "detail": 0}, i + 1)

    def _send(self, name: str, values: dict[str, float], node: int) -> None:
        layout = self.protocol.layout(name)
        frame_id, data = self.protocol.pack(name, [values.get(n, 0.0) for n in layout.names],
                                            node)
        self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

    def _send_state(self) -> None:
        meas = self.sim.read()
        pads = meas.pad_forces.reshape(self.sim.m, -1) if meas.pad_forces.size else \
            np.zeros((self.sim.m, 2))
        now = self.clock()
        heartbeat = now >= self._next_heartbeat - 1e-12
        if heartbeat:
            self._next_heartbeat = now + self.heartbeat_period
        for i, node in enumerate(self.nodes):
            status = int(meas.status) & 0b0011
            if node.latched is not None:
                status |= int(DeviceStatus.FAULT)
            if not node.enable:
                status |= int(DeviceStatus.DISABLED)
            c = node.tx % 16
            self._send("STATE", {"stroke": meas.q_a[i], "force": meas.tau_a[i],
                                 "q_passive": meas.q_p[i], "status": status, "counter": c},
                       i + 1)
            self._send("PADS", {"fsr_proximal": pads[i, 0], "fsr_middle": pads[i, 1],
                                "counter": c}, i + 1)
            if heartbeat:
                state = (DeviceState.SAFE if node.latched is not None else
                         DeviceState.RUNNING if node.enable else DeviceState.READY)
                self._send("DEVICE_HEARTBEAT", {"state": int(state), "counter": node.tx % 256},
                           i + 1)
            node.tx += 1


def serve(emulator: Emulator, dt: float, clock: Clock, duration: float | None = None,
          before_step: Callable[[int], None] | None = None,
          stop: Callable[[], bool] | None = None) -> None:
    """Pace ``emulator`` at one step per ``dt`` on ``clock`` from ``emulator.started``, for
    ``duration`` seconds (``None``: until ``stop()`` is true, checked every period).
    ``before_step(k)`` runs before period ``k`` (a fault injector). A late period is
    stepped at once, without catching up on what passed: the firmware's clock, not the
    period count, drives its watchdog."""
    k = 0
    while (duration is None or k * dt < duration) and not (stop is not None and stop()):
        target = emulator.started + k * dt
        clock.sleep_until(target)
        if before_step is not None:
            before_step(k)
        emulator.step()
        k = max(k + 1, int((clock.now() - emulator.started) // dt) + 1)
