"""Consecutive starts of the shipped two-process bench, optionally beside a CPU hog: does the
host arm every time?

One emulator process serves the bench's pseudo-terminal (``qprender emulate``) for the whole
run; the host (``qprender run bench.yaml``) is started ``starts`` times one after the other,
each for ``duration`` seconds, exactly as a user starts it. ``hog`` busy-looping processes
load the machine meanwhile (6 on 2 cores gives a load of about 8). Each start is classified:

- ``armed``: the handshake succeeded (the run ended normally, or the safety filter latched
  the safe state later, which on a loaded machine is a deadline-miss trip, not an arming
  failure);
- ``arm_failed``: ``the device did not arm`` (what issue 29 saw in 3 of 5 starts);
- ``crashed``: anything else (a traceback, an unexpected exit code).

Starts whose summary reports a device fault (a heartbeat lapse the firmware reported during
the handshake) are counted apart. Run it with
``python -m qprender.benchmarks.bench_starts STARTS [--hog N] [--duration S]``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from qprender.resources import devices_dir

_HOG = "while True: pass"


@dataclass
class StartsReport:
    starts: int
    hog: int
    outcomes: dict[str, int]
    handshake_faults: int
    wall_s: float
    load_average: tuple[float, float, float]
    failures: list[str] = field(default_factory=list)

    def ok(self) -> bool:
        return self.outcomes.get("armed", 0) == self.starts and self.handshake_faults == 0


def _qprender(*args: str) -> list[str]:
    return [sys.executable, "-m", "qprender", *args]


def bench_folder(folder: Path) -> Path:
    """The shipped bench config, its pseudo-terminal link and device file made absolute,
    written into ``folder``."""
    shipped = devices_dir() / "index_finger" / "configs" / "bench-slcan.yaml"
    text = shipped.read_text(encoding="utf-8")
    text = text.replace("/tmp/qprender-bench-slcan", str(folder / "slcan"))
    text = text.replace("../device.yaml", str(devices_dir() / "index_finger" / "device.yaml"))
    config = folder / "bench.yaml"
    config.write_text(text, encoding="utf-8")
    return config


def classify(returncode: int, out: str, err: str) -> str:
    """``armed``, ``arm_failed`` or ``crashed`` (module docstring)."""
    text = out + err
    if "did not arm" in text:
        return "arm_failed"
    if "Traceback" in text:
        return "crashed"
    if returncode == 0 or (returncode == 1 and "latched the safe state" in text):
        return "armed"
    return "crashed"


def bench_starts(starts: int, hog: int = 6, duration: float = 0.5) -> StartsReport:
    """Start the bench's host ``starts`` times beside ``hog`` busy processes."""
    env = {**os.environ, "COLUMNS": "200", "PYTHONUNBUFFERED": "1"}
    hogs = [subprocess.Popen([sys.executable, "-c", _HOG]) for _ in range(hog)]
    outcomes: Counter[str] = Counter()
    failures: list[str] = []
    handshake_faults = 0
    begin = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        config = bench_folder(folder)
        emulator = subprocess.Popen(_qprender("emulate", str(config), "--report",
                                              str(folder / "report.json")),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    env=env)
        try:
            deadline = time.monotonic() + 60
            while not (folder / "slcan").exists():
                if emulator.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"the emulator did not start: {emulator.communicate()}")
                time.sleep(0.05)
            for k in range(starts):
                host = subprocess.run(_qprender("run", str(config), "--duration",
                                                str(duration), "--no-log"),
                                      capture_output=True, text=True, env=env, timeout=120)
                outcome = classify(host.returncode, host.stdout, host.stderr)
                outcomes[outcome] += 1
                if "device faults" in host.stdout:
                    handshake_faults += 1
                if outcome != "armed":
                    failures.append(f"start {k}: exit {host.returncode}: "
                                    f"{(host.stdout + host.stderr).strip()[-400:]}")
                print(f"start {k + 1}/{starts}: {outcome}", flush=True)
        finally:
            emulator.send_signal(signal.SIGINT)
            emulator.communicate(timeout=30)
            for p in hogs:
                p.kill()
                p.wait()
    return StartsReport(starts, hog, dict(outcomes), handshake_faults,
                        time.monotonic() - begin, os.getloadavg(), failures)


def report_out(report: StartsReport | Any, path: Path | None) -> int:
    """Print a report (a dataclass with ``ok()``) as JSON, write it to ``path`` when given;
    the exit status: 0 when it is ok."""
    text = json.dumps(asdict(report), indent=1)
    print(text)
    if path is not None:
        path.write_text(text, encoding="utf-8")
    return 0 if report.ok() else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("starts", type=int)
    parser.add_argument("--hog", type=int, default=6, help="busy processes beside the bench")
    parser.add_argument("--duration", type=float, default=0.5, help="each run's length [s]")
    parser.add_argument("--json", type=Path, help="write the report here")
    args = parser.parse_args(argv)
    return report_out(bench_starts(args.starts, args.hog, args.duration), args.json)


if __name__ == "__main__":
    sys.exit(main())
