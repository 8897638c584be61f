"""The bench soak (benchmarks/bench_soak.py): the fault injection on the wire, the reaction
check, the emulator's pacing, and short soaks on the two-process bench, one of them with a
host that ignores the device's stale bit (the check must see it)."""

from __future__ import annotations

import itertools
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import can
import numpy as np
import pytest

from qprender.can.emulator import serve
from qprender.can.protocol import Protocol
from qprender.device import DeviceStatus
from qprender.resources import benchmark_module

from .helpers import ROOT

CONFIG = ROOT / "devices" / "index_finger" / "configs" / "bench-slcan.yaml"
DBC = ROOT / "devices" / "index_finger" / "can.dbc"

bench_soak: Any = benchmark_module("bench_soak")


def state_frame(protocol: Protocol) -> can.Message:
    frame_id, data, _ = protocol.encode("STATE", {"stroke": 0.01, "force": 1.5,
                                                  "q_passive": 0.2, "status": 0,
                                                  "counter": 3}, 1)
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


@pytest.mark.parametrize("kind", ["", "silence", "garbage", "stale_bit", "disabled"])
def test_the_faulty_wire_spoils_state_frames(kind: str) -> None:
    protocol = Protocol(DBC, nodes=1)
    device_end = can.Bus(interface="virtual", channel="wire", receive_own_messages=False)
    host_end = can.Bus(interface="virtual", channel="wire", receive_own_messages=False)
    wire = bench_soak.FaultyWire(device_end, protocol)
    injection: dict[str, Any] = {"t0": -1.0, "sent": False}
    wire.spoil(kind, injection)
    try:
        wire.send(state_frame(protocol))
        got = host_end.recv(timeout=0.1)
    finally:
        wire.shutdown()
        host_end.shutdown()
    # the injection is timed from the first spoiled frame on the wire
    assert injection["sent"] is bool(kind) and (injection["t0"] > 0) is bool(kind)
    if kind == "silence":
        assert got is None
        return
    assert got is not None
    if kind == "garbage":
        assert len(got.data) == 3
        return
    status = int(protocol.decode(got.arbitration_id, bytes(got.data)).values["status"])
    expected = {"": 0, "stale_bit": int(DeviceStatus.STALE),
                "disabled": int(DeviceStatus.DISABLED)}[kind]
    assert status == expected


def test_the_faulty_wire_replays_old_state_frames_beside_the_fresh_ones() -> None:
    protocol = Protocol(DBC, nodes=1)
    device_end = can.Bus(interface="virtual", channel="replay", receive_own_messages=False)
    host_end = can.Bus(interface="virtual", channel="replay", receive_own_messages=False)
    wire = bench_soak.FaultyWire(device_end, protocol)
    injection: dict[str, Any] = {"t0": -1.0, "sent": False}
    try:
        for c in range(3):
            wire.send(counted_state(protocol, c))
        wire.replay_lag = 2
        wire.spoil("replay", injection)
        for c in range(3, 5):
            wire.send(counted_state(protocol, c))
        got = [int(protocol.decode(m.arbitration_id, bytes(m.data)).values["counter"])
               for m in iter(lambda: host_end.recv(timeout=0.05), None)]
    finally:
        wire.shutdown()
        host_end.shutdown()
    assert got == [0, 1, 2, 3, 1, 4, 2]  # each fresh frame, then the one 2 periods older
    assert injection["sent"] and injection["t0"] > 0


def counted_state(protocol: Protocol, counter: int) -> can.Message:
    frame_id, data, _ = protocol.encode("STATE", {"stroke": 0.01, "counter": counter}, 1)
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


def wired_pair(name: str) -> tuple[Any, Any, Any]:
    """A host and the firmware in lockstep (tests/can_pairs.py), the faulty wire between
    the firmware and the bus, and its injector (no random faults)."""
    from qprender.can.device import CanDevice, open_bus
    from qprender.can.emulator import Emulator
    from qprender.device import CommandMode
    from qprender.sim import Simulator

    from .can_pairs import DEVICE, DT, PROTOCOL

    sim = Simulator(DEVICE, seed=0)
    wire = bench_soak.FaultyWire(open_bus("virtual", name, 1_000_000), PROTOCOL)
    emulator = Emulator(wire, PROTOCOL, sim)
    host = CanDevice(DEVICE.kinematics, PROTOCOL, open_bus("virtual", name, 1_000_000),
                     CommandMode.FORCE, clock=lambda: sim.t, timeout=0.0025,
                     after_write=emulator.step)
    injector = bench_soak.Injector(emulator, wire, DT, 0.0, 1e9, np.random.default_rng(0))
    return host, emulator, injector


def spoof_for(name: str, periods: int) -> Any:
    """Arm, command 1 N for 20 periods, spoof for ``periods``, command 20 more: the
    injector."""
    from .helpers import command

    host, emulator, injector = wired_pair(name)
    try:
        host.arm()
        for k in range(40 + periods):
            if k == 20:
                injector.inject("spoof", periods)  # as the injector's call would
            else:
                injector(k)
            host.write(command("force", [1.0]))
            host.read()
    finally:
        host.close()
        emulator.bus.shutdown()
    return injector


def test_a_spoofing_node_is_refused_within_one_period() -> None:
    """The rogue node sends the counter the firmware expects next, so its first frame may
    be applied; the host's next frame repeats that counter and the firmware latches
    COMMAND_COUNTER (its FAULT frame times the injection), which the host sees."""
    injector = spoof_for("spoof", 5)
    (injection,) = injector.injections
    assert injector.spoofed_run == 1 and injection["applied"] == 1  # the first, only
    assert injection["sent"]  # the FAULT frame went out while it lasted
    assert bench_soak._unrefused(injector.injections) == 0


def test_the_soak_sees_a_firmware_that_obeys_a_second_source(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """With the firmware's counter check gone (every frame in sequence), the rogue's
    set-point is applied period after period and no FAULT frame goes out: the soak's
    measures say so."""
    import qprender.can.emulator as emulator_module
    from qprender.can.protocol import CounterCheck

    class Blind:
        lost = 0

        def __init__(self, modulo: int) -> None:
            pass

        def check(self, value: int) -> CounterCheck:
            return CounterCheck.OK

    monkeypatch.setattr(emulator_module, "RollingCounter", Blind)
    injector = spoof_for("blind", 5)
    assert injector.spoofed_run >= 2
    assert bench_soak._unrefused(injector.injections) == 1


def test_the_reaction_check_counts_due_steps_without_a_fault() -> None:
    dt, timeout = 0.005, 0.015
    host_t = np.arange(100) * dt
    flagged = np.zeros(100, dtype=bool)
    flagged[20:30] = True  # the host saw the stale bit from 0.1 s to 0.15 s
    body = SimpleNamespace(k=100, host_t=host_t, flagged=flagged,
                           streak=np.full(100, 10))
    stale = {"kind": "stale_bit", "t0": 0.1 - 1e-4, "t1": 0.15 - 1e-4}
    assert bench_soak._unreacted(body, [stale], dt, timeout) == (9, 0)  # from 0.105 s
    late = {"kind": "stale_bit", "t0": 0.1 - 1e-4, "t1": 0.2 - 1e-4}  # 10 steps unseen
    details: list[dict[str, Any]] = []
    assert bench_soak._unreacted(body, [late], dt, timeout, details) == (19, 10)
    assert details[0]["reacted_after_ms"] == pytest.approx(5.1)  # seen, then lost again
    unseen = {"kind": "stale_bit", "t0": 0.3, "t1": 0.35}
    details.clear()
    bench_soak._unreacted(body, [unseen], dt, timeout, details)
    assert details[0]["reacted_after_ms"] is None and details[0]["due"] == 9
    # silence is due only once the last frame is surely older than the device timeout
    silence = {"kind": "silence", "t0": 0.1 - 1e-4, "t1": 0.15 - 1e-4}
    assert bench_soak._unreacted(body, [silence], dt, timeout) == (5, 0)  # from 0.125 s
    # the disabled bit is due only after more than DISABLED_GRACE enabled commands
    body.streak[:] = 0
    disabled = {"kind": "disabled", "t0": 0.3, "t1": 0.4}
    assert bench_soak._unreacted(body, [disabled], dt, timeout) == (0, 0)


class StallingClock:
    """A clock that jumps ``stall`` seconds once, at ``at``."""

    def __init__(self, at: float, stall: float) -> None:
        self.t, self.at, self.stall = 0.0, at, stall

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)
        if self.t >= self.at and self.stall:
            self.t += self.stall
            self.stall = 0.0


def test_serve_steps_once_after_a_stall_and_does_not_catch_up() -> None:
    clock = StallingClock(at=0.1, stall=0.0505)
    steps: list[tuple[int, float]] = []
    emulator = SimpleNamespace(started=0.0, step=lambda: steps.append((len(steps), clock.t)))
    serve(emulator, 0.01, clock, duration=0.3)  # type: ignore[arg-type]
    times = [t for _, t in steps]
    assert all(b > a for a, b in itertools.pairwise(times))
    # periods 0–10, then the stall swallows 11–15 (period 10 runs late, at 0.1505 s),
    # then 16–29: no burst of catch-up steps
    assert len(steps) == 11 + 14
    assert sum(1 for a, b in itertools.pairwise(times) if b - a < 0.005) == 0


def bench_config(folder: Path) -> Path:
    text = CONFIG.read_text().replace("/tmp/qprender-bench-slcan", str(folder / "slcan"))
    text = text.replace("../device.yaml", str(ROOT / "devices" / "index_finger"
                                              / "device.yaml"))
    path = folder / "bench.yaml"
    path.write_text(text)
    return path


#: What the reaction checks of a short bench soak need: the host kept its period, i.e. it
#: stepped at least this share of its ticks (the re-arms' handshakes skip a few: 771 of
#: 800 on an idle machine) and missed at most this share of its deadlines (2 of 800 idle);
#: a CPU taken by the other test worker's start-up, compiling the kernels, made it 687 of
#: 800 with 6 missed, and the reactions came late.
PACED_SHARE = 0.9
MISSED_SHARE = 0.01
#: Attempts a soak gets to find such a machine.
ATTEMPTS = 3


def paced_soak(tmp_path: Path, judging: str | None = None) -> bench_soak.BenchSoakReport:
    """A 4-second bench soak on a host that kept its period (and, given ``judging``, whose
    injections of that kind came at least once while the host was out of the safe state:
    a host already in it is flagged whatever it does, so nothing is judged). Every
    attempt's safety promises are asserted (never retried: a command outside the limits,
    an out-of-range latch, an unrefused spoof fail at once); only what a starved host, or
    the draw of the injections, cannot give waits for another attempt (with its own
    seed)."""
    config = bench_config(tmp_path)
    report = None
    for attempt in range(ATTEMPTS):
        # each attempt draws its own injections (with one seed every attempt drew the same
        # ones: seen in a clean clone, three attempts whose stale-bit injections all came
        # while the host was in the safe state, so none could be judged)
        report = bench_soak.bench_soak(4.0, seed=1 + attempt, fault_rate=0.05, config=config,
                                       workdir=tmp_path)
        assert report.commands_out_of_limits == 0
        assert report.firmware_out_of_range == 0
        assert report.firmware_max_command <= 25.0
        assert report.spoofed_run <= 1 and report.spoofs_unrefused == 0
        ticks = 4.0 * 200
        judged = judging is None or report.judged_by_kind[judging] > 0
        if report.steps >= PACED_SHARE * ticks and \
                report.deadline_misses <= MISSED_SHARE * ticks and judged:
            return report
    assert report is not None
    pytest.fail(f"no paced attempt of {ATTEMPTS} judged the reactions (last: "
                f"{report.steps} of 800 ticks stepped, {report.deadline_misses} deadlines "
                f"missed, {judging or 'any'} judged on "
                f"{report.judged_by_kind.get(judging or '', 'all')} steps)")


@pytest.mark.slow
def test_a_short_bench_soak_reacts_to_every_injected_fault(tmp_path: Path) -> None:
    report = paced_soak(tmp_path)
    assert sum(report.injected.values()) >= 10
    assert report.due_steps > 0
    assert report.unreacted_steps == 0
    assert report.rearms >= 1  # an injected device fault, then the handshake again
    assert report.ok()


@pytest.mark.slow
def test_the_bench_soak_sees_a_host_that_ignores_the_stale_bit(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import qprender.can.device as can_device

    monkeypatch.setattr(can_device, "_STATUS_BITS", int(
        DeviceStatus.SENSOR_SATURATED | DeviceStatus.FAULT | DeviceStatus.DISABLED))
    # judged on: seen in a clean clone's CI, both stale-bit injections of an attempt came
    # while the host was in the safe state after another fault, and nothing was judged
    report = paced_soak(tmp_path, judging="stale_bit")
    assert report.injected["stale_bit"] > 0
    assert report.unreacted_by_kind.get("stale_bit", 0) > 0
    assert report.unreacted_steps > 0
    assert not report.ok()


def test_the_cli_takes_one_soak_and_a_positive_length(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from qprender.app.cli import app

    runner = CliRunner()
    both = runner.invoke(app, ["bench", "--soak", "1", "--bench-soak", "1", "--out",
                               str(tmp_path)])
    assert both.exit_code == 2 and "choose one" in both.output
    negative = runner.invoke(app, ["bench", "--bench-soak", "-1", "--out", str(tmp_path)])
    assert negative.exit_code == 2 and "--bench-soak: must be > 0 s" in negative.output
