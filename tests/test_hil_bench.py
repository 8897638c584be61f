"""The two-process hardware-in-the-loop bench (docs/safety.md): the emulator in its own process
and on its own clock, `qprender run` in another, linked by SLCAN over a pseudo-terminal (no
network). The host runs exactly its real-hardware path: paced on time.monotonic(), the
arming handshake, the watchdogs, the signals. Each test reads what the firmware saw from
the emulator's JSON report."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from .helpers import ROOT, log_messages

CONFIG = ROOT / "devices" / "index_finger" / "configs" / "bench-slcan.yaml"
DT = 1 / 200
ENGAGE, MAX_FORCE, HEARTBEAT_TIMEOUT = 0.2, 25.0, 0.05

pytestmark = pytest.mark.slow


def _fifo_allowed() -> bool:
    """SCHED_FIFO is permitted here (root, CAP_SYS_NICE or an rtprio limit); probed in a
    child, so this process keeps its scheduler."""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


#: What these tests need to be honest on a loaded machine: the bench's two processes at a
#: real-time priority, as a hardware bench runs them (docs/control-loop.md), so that other
#: processes cannot stall a 5 ms period for the 45 ms the host's deadline watchdog allows.
#: Without it (not permitted here), load can trip that watchdog, a correct trip that the
#: tests retry; the safety promises checked are the same either way.
PRIORITY = "  realtime_priority: 50\n" if _fifo_allowed() else ""


def qprender(*args: str, **kw: Any) -> subprocess.Popen[str]:
    env = {**os.environ, "COLUMNS": "100", "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "qprender", *args], text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, **kw)


class Bench:
    """An emulator process serving a pseudo-terminal in ``folder``, and the config. The test
    stops it (`stop()`); ``seconds`` is only a backstop for a test that died, long
    enough for three host starts on a loaded machine (a start took 20 s at load 8)."""

    def __init__(self, folder: Path, seconds: float = 300.0) -> None:
        self.folder = folder
        self.link = folder / "slcan"
        text = CONFIG.read_text().replace("/tmp/qprender-bench-slcan", str(self.link))
        text = text.replace("../device.yaml", str(ROOT / "devices" / "index_finger"
                                                  / "device.yaml"))
        text = text.replace("control:\n  rate_hz: 200\n", f"control:\n  rate_hz: 200\n{PRIORITY}")
        self.config = folder / "bench.yaml"
        self.config.write_text(text)
        self.report = folder / "report.json"
        self.emulator = qprender("emulate", str(self.config), "--duration", str(seconds),
                                 "--report", str(self.report))
        deadline = time.monotonic() + 20
        while not self.link.exists():
            assert self.emulator.poll() is None, self.emulator.communicate()
            assert time.monotonic() < deadline, "the emulator did not start"
            time.sleep(0.05)

    def host(self, *args: str) -> subprocess.Popen[str]:
        return qprender("run", str(self.config), "--log", str(self.folder / "run.mcap"),
                        *args)

    def stop(self) -> dict[str, Any]:
        """Stop the emulator (Ctrl-C) and read its report."""
        if self.emulator.poll() is None:
            self.emulator.send_signal(signal.SIGINT)
        out, err = self.emulator.communicate(timeout=20)
        assert self.emulator.returncode == 0, out + err
        report: dict[str, Any] = json.loads(self.report.read_text())
        return report


@pytest.fixture
def bench(tmp_path: Path) -> Any:
    b = Bench(tmp_path)
    yield b
    if b.emulator.poll() is None:
        b.emulator.kill()
        b.emulator.communicate()


def wait_armed(bench: Bench, host: subprocess.Popen[str], timeout: float = 20.0) -> bool:
    """Until the host's log has steps (it armed and runs), so that a signal hits the loop.
    False when the host tripped its own deadline watchdog first: this VM stalls 14–90 ms
    now and then, and a stall in the first second of a run is a correct trip, not what the
    test is about."""
    from qprender.app.log import read_log

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if host.poll() is not None:
            out, err = host.communicate()
            assert "deadline_misses" in err, out + err  # any other end is a failure
            return False
        log = bench.folder / "run.mcap"
        if log.exists() and log.stat().st_size > 20_000 and read_log(log).steps > 100:
            return True
        time.sleep(0.1)
    raise AssertionError("the host never ran")


def running_host(bench: Bench, tries: int = 3) -> subprocess.Popen[str]:
    """A host that armed and runs; started again (at most ``tries`` times) when a VM stall
    tripped its deadline watchdog before the test could act."""
    for _ in range(tries):
        (bench.folder / "run.mcap").unlink(missing_ok=True)  # never an earlier try's log
        host = bench.host("--duration", "60")
        if wait_armed(bench, host):
            return host
    raise AssertionError(f"the host tripped on deadline misses {tries} times in a row")


def faults_after(report: dict[str, Any], t: float) -> list[dict[str, Any]]:
    return [f for f in report["faults"] if f["t"] is not None and f["t"] > t]


def test_the_host_arms_ramps_up_and_ends_with_the_final_frame(tmp_path: Path) -> None:
    for attempt in range(3):  # a VM stall that trips the host's deadline watchdog: again
        (folder := tmp_path / f"try{attempt}").mkdir()
        bench = Bench(folder)
        host = bench.host("--duration", "2")
        out, err = host.communicate(timeout=60)
        report = bench.stop()
        if host.returncode == 0:
            break
        assert host.returncode == 1 and "deadline_misses" in err, out + err
    else:
        raise AssertionError("the host tripped on deadline misses 3 times in a row")
    # armed after the firmware had latched NEVER_ARMED (the host started late): it ran
    assert report["enabled"] >= 0.9 * 2.0 / DT, report
    # the engage ramp, on the firmware's clock: never above the ramp from the first command
    for t, _node, value in report["early"]:
        assert abs(value) <= min(1.0, (t + 2 * DT) / ENGAGE) * MAX_FORCE + 0.011, (t, value)
    # the last command was the final disable frame, before the heartbeat stopped
    last = report["last_command"]
    assert last["enable"] is False and last["value"] == 0.0
    lapses = [f for f in report["faults"] if f["code"] == "host_heartbeat_timeout"]
    assert all(f["t"] > last["t"] for f in lapses)
    # the two-process bench's log: every message valid against its own schema
    counts, _, failures = log_messages(folder / "run.mcap")
    assert not failures, failures[:3]
    assert counts["/control"] >= 0.9 * 2.0 / DT and counts["/device"] >= 1


@pytest.mark.parametrize("signals", [["SIGINT"], ["SIGTERM"], ["SIGHUP"],
                                     ["SIGTERM", "SIGINT"], ["SIGHUP", "SIGTERM"]])
def test_a_stop_signal_ends_with_the_final_frame(bench: Bench, signals: list[str]) -> None:
    """Also a second signal 1 ms after the first: it never interrupts the shutdown."""
    host = running_host(bench)
    for k, name in enumerate(signals):
        if k:
            time.sleep(0.001)
        host.send_signal(getattr(signal, name))
    out, err = host.communicate(timeout=30)
    assert host.returncode == 1, out + err
    # the signal named is the one whose handler ran first: the first one sent, except when
    # both were pending together (the main thread inside a C call for that millisecond),
    # where CPython runs the handlers in signal-number order (SIGINT before SIGTERM)
    named = [name for name in signals
             if f"interrupted by {name}: the device was sent zero force" in err]
    assert named == [signals[0]] or (len(signals) > 1 and named == [min(
        signals, key=lambda name: int(getattr(signal, name)))]), err
    report = bench.stop()
    assert report["enabled"] > 0
    last = report["last_command"]
    assert last["enable"] is False and last["value"] == 0.0, report


def test_a_killed_host_is_stopped_by_the_firmware_watchdog(bench: Bench) -> None:
    """SIGKILL: no final frame can be sent; the firmware zeroes the force within its
    heartbeat timeout (plus one of its periods)."""
    host = running_host(bench)
    host.kill()
    host.communicate(timeout=30)
    time.sleep(0.5)
    report = bench.stop()
    last = report["last_command"]
    assert last["enable"] is True  # the host died mid-run
    lapse = next(f for f in report["faults"] if f["code"] == "host_heartbeat_timeout"
                 and f["t"] > report["last_heartbeat"])
    assert lapse["t"] - report["last_heartbeat"] <= HEARTBEAT_TIMEOUT + 2 * DT


def test_a_silent_device_makes_the_host_go_safe(bench: Bench) -> None:
    """The emulator process dies: the host sees no STATE, reacts within its timeout and
    hold, latches the safe state and exits 1 naming the cause."""
    host = running_host(bench)
    bench.emulator.kill()
    bench.emulator.communicate()
    out, err = host.communicate(timeout=30)
    assert host.returncode == 1, out + err
    assert "stale_measurement" in err or "link_lost" in err, err
    # the faulted run's log: every message valid, the safe state in the Log panel too
    counts, decoded, failures = log_messages(bench.folder / "run.mcap")
    assert not failures, failures[:3]
    assert counts["/safety"] >= 1
    assert any(m.level == 4 and "safe state" in m.message  # type: ignore[attr-defined]
               for m in decoded["/log"])


def test_a_stalled_host_is_stopped_by_the_firmware_then_goes_safe(bench: Bench) -> None:
    """The host stops for 0.3 s (SIGSTOP: as a solver that does not return): the firmware's
    watchdog zeroes the force within its timeout; when the host runs again it sees the
    missed deadlines and the device's fault, latches the safe state and exits 1, with the
    final frame."""
    host = running_host(bench)
    host.send_signal(signal.SIGSTOP)
    time.sleep(0.3)
    host.send_signal(signal.SIGCONT)
    out, err = host.communicate(timeout=30)
    assert host.returncode == 1, out + err
    assert "deadline_misses" in err or "device_fault" in err, err
    report = bench.stop()
    lapses = [f for f in report["faults"] if f["code"] == "host_heartbeat_timeout"]
    assert lapses, report["faults"]
    assert report["last_command"]["enable"] is False
