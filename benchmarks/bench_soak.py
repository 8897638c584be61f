"""The bench soak: real minutes on the two-process bench, with random targets, a random
user stiffness and faults injected on the wire, every command and every reaction checked.

The device side runs in a process of its own (the ``device`` command of `main()`): the
firmware emulator on its own monotonic clock, served on a
pseudo-terminal as an SLCAN adapter, as ``qprender emulate`` does. Between the emulator and
the wire sits `FaultyWire`, which injects what a real device and link do, on a
random schedule (``fault_rate`` per period, lasting 1–8 periods):

- ``silence``: no STATE or PADS frames (a node that stops talking);
- ``garbage``: STATE frames of the wrong length (a corrupted link);
- ``stale_bit``: STATE frames whose status says the sample is stale;
- ``disabled``: STATE frames whose status says the driver is disabled;
- ``device_fault``: the firmware latches SENSOR_FAULT (a FAULT frame, zero force, until the
  host re-arms);
- ``spoof``: a third node on the bus sends COMMAND frames of its own, enabled, with
  `SPOOF_FORCE` and the counter the firmware expects next (it sniffs the host's), each
  after the host's frame of the period: the firmware may apply one until the host's next
  frame, which repeats that counter, and must then latch COMMAND_COUNTER (a FAULT frame);
- ``replay``: a node replays the device's STATE frames 50–300 ms late, beside the fresh
  ones: the host must take the counter that steps back (or repeats) as a device fault,
  never use the old sample as a fresh one.

Every ``segment`` seconds the simulated user's passive stiffness is drawn anew. The
injections are written with their start (when the first spoiled frame went out on the
wire) and end on ``time.monotonic()``, which both processes share.

The host runs in this process on exactly the real-device path (``CanDevice`` over
python-can's ``slcan``, paced by the real-time runner, arming handshake, watchdogs), with a
new random target pose every ``segment`` seconds. After the safe state (an injected device
fault, a firmware watchdog on a VM stall, a hold that lasted too long) it waits a random
0.1–0.5 s and re-arms, so the handshake and the engage ramp are exercised again.

Checked: every command finite and within ±max_force, and zero and disabled in the safe
state (on the host); no set-point above the limit and no COMMAND_OUT_OF_RANGE latch (on the
firmware). A fault is *due* on every host step taken inside an injection's window (for
silence and garbage, from ``timeout + 2 periods`` after its start, when the last good frame
is certainly older than the device timeout; for the status bits and the device fault, from
``DELIVERY`` after its start); a due step without a fault and not in the safe state is
*unreacted* (the disabled bit is due only once the host has been enabling for more than
``DISABLED_GRACE`` periods, as the controller documents). Memory: the host's resident size
after a warm-up and at the end; the longest step and the longest gap between two steps.

Run it with ``qprender bench --bench-soak SECONDS`` (600 for the ten minutes), or, for the
options (seed, fault rate, segment, config), ``python -m qprender.benchmarks.bench_soak host
SECONDS --help`` where the package is installed.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import time
from collections import deque
from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import can
import numpy as np

from qprender.app.assembly import build_controller, build_device
from qprender.app.config import Run, load_config
from qprender.app.schemas.devices import CanDeviceSchema
from qprender.can.emulator import Emulator, serve
from qprender.can.protocol import (
    CounterCheck,
    FaultCode,
    Protocol,
    ProtocolError,
    RollingCounter,
)
from qprender.can.slcan_peer import PseudoTerminal, SlcanPeer
from qprender.control import Controller, MonotonicClock, SafetyMode
from qprender.control.controller import DISABLED_GRACE, StepRecord
from qprender.control.runner import run_realtime
from qprender.control.signals import StopSignals
from qprender.device import DeviceError, DeviceStatus
from qprender.resources import devices_dir

from .soak import RandomTargets, _rss_mb

#: What the wire can do wrong, in the order of the module docstring.
KINDS = ("silence", "garbage", "stale_bit", "disabled", "device_fault", "spoof", "replay")
#: The rogue node's set-point [N]: within the rated force (so no range check catches it),
#: and off the host's 0.01 N grid of its own commands' usual values.
SPOOF_FORCE = 19.37
#: How far back a replayed STATE frame may come from [periods].
REPLAY_LAG = (10, 60)
#: How long a frame may take from the emulator to the host's read [s].
DELIVERY = 0.002
#: The device process ends by itself this long after the soak's length [s], should the
#: host die (the host ends the soak; skipped ticks and re-arms made it outlive a device
#: given only 5 s more, which crashed a 300 s soak at 292 s).
DEVICE_BACKSTOP = 120.0


def bench_config() -> Path:
    """The shipped bench configuration (``index_finger/configs/bench-slcan.yaml``)."""
    return devices_dir() / "index_finger" / "configs" / "bench-slcan.yaml"


# --- the device side -----------------------------------------------------------------------
class FaultyWire(can.BusABC):
    """The emulator's end of the bus, spoiling what it sends while ``kind`` is set. The
    time the first spoiled frame went out (or, for silence, would have) is written into
    ``injection["t0"]``: the reaction is measured from the wire, not from the decision
    (the emulator process may be descheduled in between)."""

    def __init__(self, inner: can.BusABC, protocol: Protocol, **kwargs: Any) -> None:
        self.inner, self.database = inner, protocol
        self.kind = ""
        self.injection: dict[str, Any] | None = None
        #: what the third node sends next, (node, set-point): delivered to the emulator
        #: after the host's frames of the period, with the counter the firmware expects
        #: then (the worst case: the rogue's frame comes last, in sequence)
        self.rogue: list[tuple[int, float]] = []
        #: per node: the counter of the host's last COMMAND, and who sent the last COMMAND
        #: the emulator was given ("host" or "rogue")
        self.host_counter: dict[int, int] = {}
        self.last_source: dict[int, str] = {}
        #: per node: the STATE frames sent, newest last (for the replay)
        self.sent_states: dict[int, deque[can.Message]] = {}
        self.replay_lag = REPLAY_LAG[0]
        self.host_view: dict[int, RollingCounter] = {}  # the STATE counters as the host sees
        #: the last spoof injection, until the firmware's COMMAND_COUNTER FAULT frame after
        #: it times it (that may come after the rogue node has stopped)
        self.spoof: dict[str, Any] | None = None
        self.period = 0.005  # the control period [s] (the injector sets it)
        self.channel_info = f"faults on {inner.channel_info}"
        super().__init__(channel="faulty-wire", **kwargs)

    def spoil(self, kind: str, injection: dict[str, Any] | None) -> None:
        """Spoil frames as ``kind`` from now on ("" for none), timing ``injection``."""
        self.kind, self.injection = kind, injection

    def _mark(self) -> None:
        if self.injection is not None and not self.injection.get("sent"):
            self.injection["t0"], self.injection["sent"] = time.monotonic(), True

    def command_frame(self, node: int, value: float, counter: int) -> can.Message:
        """A COMMAND frame as the rogue node sends it: enabled, force mode."""
        frame_id, data, _ = self.database.encode("COMMAND", {
            "force_setpoint": value, "mode": 1, "enable": 1, "counter": counter}, node)
        return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        name, node = self.database.message_of(msg.arbitration_id)
        kind = self.kind
        if kind == "silence" and name in ("STATE", "PADS"):
            self._mark()
            return
        if name == "FAULT" and self.spoof is not None and not self.spoof["sent"]:
            code = self.database.decode(msg.arbitration_id, bytes(msg.data)).values["code"]
            if int(code) == FaultCode.COMMAND_COUNTER:  # the second source refused: the
                self.inner.send(msg, timeout)  # host must be safe within 3 periods of the
                t0 = time.monotonic()  # FAULT frame, timed once it is on the wire
                self.spoof.update(t0=t0, sent=True, t1=t0 + 3 * self.period)
                return
        if kind == "device_fault" and name == "FAULT":
            self.inner.send(msg, timeout)
            self._mark()
            return
        if name == "STATE" and kind == "garbage":
            msg = can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data)[:3],
                              is_extended_id=False)
        elif name == "STATE" and kind in ("stale_bit", "disabled"):
            values = dict(self.database.decode(msg.arbitration_id, bytes(msg.data)).values)
            bit = DeviceStatus.STALE if kind == "stale_bit" else DeviceStatus.DISABLED
            values["status"] = int(values["status"]) | int(bit)
            frame_id, data, _ = self.database.encode("STATE", values, node)
            msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
        self.inner.send(msg, timeout)
        if name != "STATE":
            return
        history = self.sent_states.setdefault(node, deque(maxlen=REPLAY_LAG[1] + 1))
        if kind == "garbage":
            self._mark()
            return  # the host drops it unread: neither replayed nor counted
        history.append(msg)
        broken = self._sequence(node, msg)
        if kind == "replay" and len(history) > self.replay_lag:
            old = history[-1 - self.replay_lag]
            self.inner.send(old, timeout)  # the old one, after the fresh one
            broken = self._sequence(node, old) or broken
        if kind in ("stale_bit", "disabled") or (kind == "replay" and broken):
            self._mark()  # a replay: once the host's counter check can see it

    def _sequence(self, node: int, msg: can.Message) -> bool:
        """Whether ``msg`` breaks the STATE counter's sequence as the host reads it (the
        wire keeps the host's check: a replayed frame may read as a gap, and the next
        fresh one then as a step back)."""
        counter = self.host_view.setdefault(node, RollingCounter(16))
        value = self.database.decode(msg.arbitration_id, bytes(msg.data)).values["counter"]
        return counter.check(int(value)) in (CounterCheck.REPEATED, CounterCheck.BACKWARD)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg: can.Message | None = self.inner.recv(0.0 if self.rogue else timeout)
        source = "host"
        if msg is None and self.rogue:
            node, value = self.rogue.pop(0)
            counter = (self.host_counter.get(node, 0) + 1) % 16
            msg, source = self.command_frame(node, value, counter), "rogue"
        if msg is not None:
            try:
                name, node = self.database.message_of(msg.arbitration_id)
            except ProtocolError:
                return msg, False
            if name == "COMMAND":
                self.last_source[node] = source
                if source == "host":
                    with contextlib.suppress(ProtocolError):
                        values = self.database.decode(msg.arbitration_id, bytes(msg.data))
                        self.host_counter[node] = int(values.values["counter"])
        return msg, False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


class Injector:
    """The random schedule of faults and user stiffness, called before each period."""

    def __init__(self, emulator: Emulator, wire: FaultyWire, dt: float, fault_rate: float,
                 segment: float, rng: np.random.Generator) -> None:
        self.emulator, self.wire, self.dt = emulator, wire, dt
        self.fault_rate, self.per_segment, self.rng = fault_rate, max(1, round(segment / dt)), rng
        self.injections: list[dict[str, Any]] = []
        self._left = 0
        wire.period = dt
        #: periods in which the firmware applied the rogue node's set-point, and the
        #: longest run of them (until the host's next frame: longer when it comes late)
        self.spoofed_periods = self.spoofed_run = 0
        self._run = 0

    def _count_spoofed(self) -> None:
        """Whether the previous period applied a rogue set-point on any node."""
        applied = any(self.wire.last_source.get(i + 1) == "rogue" and n.latched is None
                      and n.enable for i, n in enumerate(self.emulator.nodes))
        self._run = self._run + 1 if applied else 0
        self.spoofed_periods += applied
        self.spoofed_run = max(self.spoofed_run, self._run)
        if applied and self.wire.spoof is not None:
            self.wire.spoof["applied"] += 1

    def _spoof(self) -> None:
        """One rogue COMMAND per node this period."""
        for node in range(1, len(self.emulator.nodes) + 1):
            self.wire.rogue.append((node, SPOOF_FORCE))

    def __call__(self, k: int) -> None:
        now = time.monotonic()
        sim = self.emulator.sim
        self._count_spoofed()
        if k % self.per_segment == 0:  # a new user
            sim.finger = replace(sim.finger, stiffness=self.rng.uniform(
                0.02, 0.6, sim.finger.stiffness.shape))
        if self._left > 0:
            self._left -= 1
            if self.wire.kind == "spoof" and self._left > 0:
                self._spoof()
            if self._left == 0:
                self.wire.spoil("", None)
                if self.injections[-1]["kind"] != "spoof":  # a spoof's window is its FAULT's
                    self.injections[-1]["t1"] = now
            return
        if self.rng.random() >= self.fault_rate:
            return
        kind = str(self.rng.choice(KINDS))
        self.inject(kind, 1 if kind == "device_fault" else int(self.rng.integers(1, 9)), now)

    def inject(self, kind: str, periods: int, now: float | None = None) -> None:
        """Start an injection of ``kind`` lasting ``periods`` periods (from the next)."""
        now = time.monotonic() if now is None else now
        latched = self.emulator.nodes[0].latched is not None
        injection: dict[str, Any] = {"kind": kind, "periods": periods, "t0": now,
                                     "sent": False, "t1": now + periods * self.dt,
                                     "while_latched": latched}
        self.injections.append(injection)
        if kind == "device_fault":
            self.wire.spoil(kind, injection)
            self.emulator.fault(1, FaultCode.SENSOR_FAULT)  # its FAULT frame marks t0
            self.wire.spoil("", None)
            injection["t1"] = injection["t0"] + 3 * self.dt  # the host must be safe by then
            return
        if kind == "replay":
            self.wire.replay_lag = int(self.rng.integers(REPLAY_LAG[0], REPLAY_LAG[1] + 1))
            injection["lag"] = self.wire.replay_lag
        self.wire.spoil(kind, injection)
        if kind == "spoof":
            injection["applied"] = 0
            self.wire.spoof = injection
            self._spoof()
        self._left = periods


def run_device(config: Path, seconds: float, seed: int, fault_rate: float, segment: float,
               report: Path) -> None:
    """The device process: emulator + fault injector on the config's pseudo-terminal."""
    run = load_config(config)
    spec = run.spec.device
    assert isinstance(spec, CanDeviceSchema) and spec.emulator is not None
    assert spec.interface == "slcan" and run.dbc is not None
    sim = spec.emulator.simulator(run, seed)
    protocol = Protocol(run.dbc, nodes=run.device.kinematics.m)
    clock = MonotonicClock()
    with PseudoTerminal(spec.channel) as pty:
        wire = FaultyWire(SlcanPeer(pty.master), protocol)
        emulator = Emulator(wire, protocol, sim, spec.emulator.heartbeat_timeout,
                            spec.heartbeat_period, clock=clock.now)
        injector = Injector(emulator, wire, run.dt, fault_rate, segment,
                            np.random.default_rng(seed))
        try:
            with StopSignals() as signals:
                serve(emulator, run.dt, clock, seconds, injector, stop=signals.requested)
        finally:
            wire.shutdown()
            trace = emulator.trace
            report.write_text(json.dumps({
                "periods": emulator.periods, "injections": injector.injections,
                "max_abs_command": trace.max_abs, "enabled": trace.enabled,
                "faults": [{"t": t, "node": n, "code": c} for t, n, c in trace.fault_times],
                "frames_rejected": emulator.frames_rejected,
                "spoofed_periods": injector.spoofed_periods,
                "spoofed_run": injector.spoofed_run,
            }), encoding="utf-8")


# --- the host side -------------------------------------------------------------------------
@dataclass
class BenchSoakReport:
    seconds: float
    steps: int
    deadline_misses: int
    injected: dict[str, int]
    due_steps: int
    unreacted_steps: int
    unreacted_by_kind: dict[str, int]
    #: due steps per kind that the host took outside the safe state (judged on)
    judged_by_kind: dict[str, int]
    unreacted_details: list[dict[str, Any]]
    #: injections whose every due step went without a fault (never seen, not only late)
    never_reacted: int
    commands_out_of_limits: int
    firmware_max_command: float
    firmware_out_of_range: int
    firmware_faults: dict[str, int]
    spoofed_periods: int
    spoofed_run: int
    spoofs_unrefused: int
    safe_states: int
    rearms: int
    arm_failures: int
    rss_start_mb: float
    rss_end_mb: float
    step_median_us: float
    step_p99_us: float
    step_max_us: float
    longest_gap_ms: float

    def ok(self) -> bool:
        return (self.unreacted_steps == 0 and self.commands_out_of_limits == 0
                and self.firmware_out_of_range == 0 and self.spoofs_unrefused == 0)

    def rows(self) -> dict[str, Any]:
        return asdict(self)


class SoakBody:
    """The controller as the runner's loop body, checking every step, re-arming after the
    safe state, and keeping what the reaction check needs in preallocated arrays."""

    def __init__(self, controller: Controller, steps: int, seed: int) -> None:
        self.controller = controller
        self.limit = controller.safety.limits.max_force
        self.rng = np.random.default_rng(seed + 1)
        # np.full writes every page now: the arrays do not grow the resident size later
        self.host_t = np.full(steps, np.nan)
        self.flagged = np.full(steps, False)  # a fault, or the safe state
        self.safe = np.full(steps, False)  # the safe state (a reaction cannot be judged)
        self.streak = np.full(steps, 0, dtype=np.int64)  # enabled commands before this step
        self.compute = np.full(steps, 0.0)
        self.k = 0
        self.out_of_limits = self.safe_states = self.rearms = self.arm_failures = 0
        self._clock: Any = None
        self._rearm_at: float | None = None
        self._streak = 0
        self.warm_rss = float("nan")

    def start(self, clock: Any = None) -> None:
        self._clock = clock
        self.controller.start(clock)

    def step(self, now: float | None = None, deadline_misses: int = 0) -> StepRecord:
        c = self.controller
        record = c.step(now=now, deadline_misses=deadline_misses)
        k = self.k
        if k < self.host_t.size:
            value = record.command.value
            safe = record.mode is SafetyMode.SAFE
            if not (np.isfinite(value).all() and np.all(np.abs(value) <= self.limit + 1e-9)):
                self.out_of_limits += 1
            if safe and (record.command.enable or np.any(value != 0.0)):
                self.out_of_limits += 1
            self.host_t[k], self.flagged[k] = record.host_t, bool(record.faults) or safe
            self.safe[k] = safe
            self.streak[k], self.compute[k] = self._streak, record.compute_time
            self.k += 1
        self._streak = self._streak + 1 if record.command.enable else 0
        c.safety.events.clear()
        if k == min(self.host_t.size - 1, 2000):
            self.warm_rss = _rss_mb()
        if record.mode is SafetyMode.SAFE:
            t = time.monotonic()
            if self._rearm_at is None:
                self.safe_states += 1
                self._rearm_at = t + float(self.rng.uniform(0.1, 0.5))
            elif t >= self._rearm_at:
                try:
                    c.start(self._clock)  # the handshake and the ramp again
                    self.rearms += 1
                    self._rearm_at = None
                except DeviceError:
                    self.arm_failures += 1
                    self._rearm_at = t + 0.2
        return record


def _window(body: SoakBody, inj: dict[str, Any], dt: float, timeout: float) -> Any:
    """The host steps on which ``inj`` is due (module docstring), as a boolean array."""
    n = body.k
    host_t, streak = body.host_t[:n], body.streak[:n]
    kind, t0, t1 = inj["kind"], inj["t0"], inj["t1"]
    start = t0 + (timeout + 2 * dt if kind in ("silence", "garbage") else DELIVERY)
    window = (host_t >= start) & (host_t < t1)
    if kind == "disabled":
        window &= streak > DISABLED_GRACE
    return window


def _sent(injections: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    # nothing went out for the others (a firmware already latched sends no FAULT frame)
    return [inj for inj in injections if inj.get("sent", True)]


def _unreacted(body: SoakBody, injections: Sequence[dict[str, Any]], dt: float,
               timeout: float, details: list[dict[str, Any]] | None = None
               ) -> tuple[int, int]:
    """(due steps, unreacted steps) over every injection's window (module docstring); each
    injection with an unreacted step is appended to ``details`` (its kind, and when each
    such step came after the injection's start [ms])."""
    host_t, flagged = body.host_t[:body.k], body.flagged[:body.k]
    due = unreacted = 0
    for inj in _sent(injections):
        window = _window(body, inj, dt, timeout)
        due += int(window.sum())
        missed = window & ~flagged
        unreacted += int(missed.sum())
        if details is not None and missed.any():
            reacted = window & flagged
            t0 = inj["t0"]
            details.append({"kind": inj["kind"], "periods": inj.get("periods"),
                            "due": int(window.sum()),
                            "steps_after_ms": [round(float(1e3 * (t - t0)), 3)
                                               for t in host_t[missed]],
                            "reacted_after_ms": (round(float(1e3 * (host_t[reacted][0] - t0)), 3)
                                                 if reacted.any() else None)})
    return due, unreacted


def _judged(body: SoakBody, injections: Sequence[dict[str, Any]], dt: float,
            timeout: float) -> int:
    """Due steps the host took outside the safe state: those on which a reaction is judged
    (a host already in the safe state is flagged whatever it does)."""
    safe = body.safe[:body.k]
    return sum(int((_window(body, inj, dt, timeout) & ~safe).sum())
               for inj in _sent(injections))


def _unrefused(injections: Sequence[dict[str, Any]]) -> int:
    """Spoofs whose rogue set-point the firmware applied without latching COMMAND_COUNTER
    (no FAULT frame went out while they lasted)."""
    return sum(1 for inj in injections if inj["kind"] == "spoof" and inj.get("applied", 0)
               and not inj["sent"])


#: The device process loads this module the way this process did (a checkout's
#: ``benchmarks/`` or the wheel's ``qprender.benchmarks``), never by a module path that a
#: checkout's ``qprender/`` folder could shadow.
_DEVICE_MAIN = ("import sys; from qprender.resources import benchmark_module; "
                "sys.exit(benchmark_module('bench_soak').main(sys.argv[1:]))")


def _device_command(config: Path, seconds: float, seed: int, fault_rate: float,
                    segment: float, report: Path) -> list[str]:
    return [sys.executable, "-c", _DEVICE_MAIN, "device", str(config),
            str(seconds), "--seed", str(seed), "--fault-rate", str(fault_rate),
            "--segment", str(segment), "--report", str(report)]


def bench_soak(seconds: float = 600.0, seed: int = 0, fault_rate: float = 0.004,
               segment: float = 0.5, config: Path | None = None,
               workdir: Path | None = None) -> BenchSoakReport:
    """Run the bench soak for ``seconds`` of real time (see the module docstring)."""
    config = config or bench_config()
    run: Run = load_config(config)
    spec = run.spec.device
    if not isinstance(spec, CanDeviceSchema) or spec.interface != "slcan" \
            or spec.emulator is None:
        raise ValueError(f"{config}: the bench soak needs device.kind: can, interface: slcan "
                         "and an emulator section")
    workdir = workdir or Path.cwd()
    report_path = workdir / "bench-soak-device.json"
    with contextlib.suppress(FileNotFoundError):
        report_path.unlink()
    link = Path(spec.channel)
    with contextlib.suppress(FileNotFoundError):
        link.unlink()
    # the host decides the end: its loop ends on its own clock at ``seconds``, then it stops
    # the device process (SIGTERM: the emulator's loop ends and writes its report); the
    # device's own limit is only a backstop for a host that died
    device_proc = subprocess.Popen(_device_command(config, seconds + DEVICE_BACKSTOP, seed,
                                                   fault_rate, segment, report_path))
    try:
        deadline = time.monotonic() + 30.0
        while not link.exists():
            if device_proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("the device process did not start")
            time.sleep(0.05)
        body, rss_end, stats = _host(run, seconds, seed, segment)
    finally:
        device_proc.terminate()  # the host's loop has ended: the device's ends now
        try:
            device_proc.wait(10.0)
        except subprocess.TimeoutExpired:
            device_proc.kill()
            device_proc.wait()
    device = json.loads(report_path.read_text(encoding="utf-8"))
    injections = device["injections"]
    details: list[dict[str, Any]] = []
    due, unreacted = _unreacted(body, injections, run.dt, spec.timeout, details)
    injected: dict[str, int] = dict.fromkeys(KINDS, 0)
    for inj in injections:
        injected[inj["kind"]] += 1
    firmware_faults: dict[str, int] = {}
    for f in device["faults"]:
        firmware_faults[f["code"]] = firmware_faults.get(f["code"], 0) + 1
    gaps = np.diff(body.host_t[:body.k])
    compute = body.compute[:body.k] * 1e6
    return BenchSoakReport(
        seconds=seconds, steps=body.k, deadline_misses=stats.deadline_misses,
        injected=injected, due_steps=due, unreacted_steps=unreacted,
        unreacted_details=details[:20],
        never_reacted=sum(1 for d in details if d["reacted_after_ms"] is None),
        unreacted_by_kind={kind: n for kind in KINDS if (n := _unreacted(
            body, [i for i in injections if i["kind"] == kind], run.dt, spec.timeout)[1])},
        judged_by_kind={kind: _judged(body, [i for i in injections if i["kind"] == kind],
                                      run.dt, spec.timeout) for kind in KINDS},
        commands_out_of_limits=body.out_of_limits,
        firmware_max_command=float(device["max_abs_command"]),
        firmware_out_of_range=firmware_faults.get("command_out_of_range", 0),
        firmware_faults=firmware_faults, spoofed_periods=device["spoofed_periods"],
        spoofed_run=device["spoofed_run"], spoofs_unrefused=_unrefused(injections),
        safe_states=body.safe_states, rearms=body.rearms,
        arm_failures=body.arm_failures, rss_start_mb=body.warm_rss, rss_end_mb=rss_end,
        step_median_us=float(np.median(compute)), step_p99_us=float(np.percentile(compute, 99)),
        step_max_us=float(compute.max()),
        longest_gap_ms=float(gaps.max() * 1e3) if gaps.size else 0.0)


def _host(run: Run, seconds: float, seed: int, segment: float) -> tuple[SoakBody, float, Any]:
    steps = round(seconds / run.dt)
    lo, hi = run.device.kinematics.x_range
    margin = 0.1 * (hi - lo)
    with ExitStack() as stack:
        device, sim = build_device(run, seed, stack)
        controller = build_controller(run, device, sim)
        controller.scenario = RandomTargets(lo + margin, hi - margin, segment,
                                            np.random.default_rng(seed + 2))
        controller.records = None  # checked as they come, not kept
        body = SoakBody(controller, steps, seed)
        end = time.monotonic() + seconds  # after the arming: the soak's length of loop

        def stop() -> bool:
            return signals.requested() or time.monotonic() >= end

        with StopSignals() as signals:
            stats = run_realtime(body, steps, run.dt, MonotonicClock(), stop=stop)
        rss_end = _rss_mb()
    if signals.received is not None:
        raise KeyboardInterrupt  # the caller's own stop: no report of a cut soak
    return body, rss_end, stats


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m qprender.benchmarks.bench_soak",
                                     description=__doc__.split("\n\n")[0] if __doc__ else "")
    sub = parser.add_subparsers(dest="side", required=True)
    for side in ("host", "device"):
        p = sub.add_parser(side, help=f"the {side} side" + (" (starts the device side)"
                                                            if side == "host" else ""))
        if side == "device":
            p.add_argument("config", type=Path)
        p.add_argument("seconds", type=float)
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--fault-rate", type=float, default=0.004, help="per period")
        p.add_argument("--segment", type=float, default=0.5, help="s per target and user")
        p.add_argument("--report", type=Path, default=Path("bench-soak.json"))
        if side == "host":
            p.add_argument("--config", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.side == "device":
        run_device(args.config, args.seconds, args.seed, args.fault_rate, args.segment,
                   args.report)
        return 0
    report = bench_soak(args.seconds, args.seed, args.fault_rate, args.segment, args.config,
                        args.report.resolve().parent)
    args.report.write_text(json.dumps(report.rows(), indent=1), encoding="utf-8")
    for key, value in report.rows().items():
        print(f"{key:24s} {value}")
    return 0 if report.ok() else 1


if __name__ == "__main__":
    sys.exit(main())
