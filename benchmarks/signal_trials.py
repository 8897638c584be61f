"""Double-signal trials: ``qprender run`` is sent two stop signals at random offsets while its
loop runs, over and over; does every run end, with its final frame?

Two paths, as a user runs them:

- ``in-process``: the shipped in-process CAN demo (``grasp-force-space-can.yaml``: the
  firmware emulator on python-can's virtual bus, in lockstep);
- ``two-process``: the shipped two-process bench (``bench-slcan.yaml``): one emulator
  process serves the pseudo-terminal for all trials, each trial starts a host.

A trial starts the host with a log, waits until the log shows it stepping, waits a random
0–200 ms, sends a first signal (SIGINT, SIGTERM or SIGHUP), waits a random 0–5 ms and sends
a second one. It is a ``hang`` when the host has not ended 30 s later (it is then killed), a
``missing_final_frame`` when it ended without saying "the device was sent zero force"
(``Device.final_frame_sent``), ``other`` for any other end (a traceback, another exit
status), else ``ok``. Run it with
``python -m qprender.benchmarks.signal_trials TRIALS [--path in-process|two-process]``.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from qprender.resources import devices_dir

from .bench_starts import bench_folder, report_out

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
HANG_AFTER = 30.0


@dataclass
class TrialsReport:
    path: str
    trials: int
    outcomes: dict[str, int]
    wall_s: float
    load_average: tuple[float, float, float]
    failures: list[str] = field(default_factory=list)

    def ok(self) -> bool:
        return self.outcomes.get("ok", 0) == self.trials


def _stepping(log: Path, host: subprocess.Popen[str], timeout: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if host.poll() is not None:
            return False
        if log.exists() and log.stat().st_size > 20_000:
            return True
        time.sleep(0.02)
    return False


def _stacks(pid: int) -> str:
    """The hung process's threads, where py-spy is installed (else nothing)."""
    import shutil

    spy = shutil.which("py-spy")
    if spy is None:
        return ""
    dump = subprocess.run([spy, "dump", "--pid", str(pid)], capture_output=True, text=True,
                          timeout=60)
    return "\n" + dump.stdout[-3000:]


def trial(config: Path, folder: Path, rng: random.Random, env: dict[str, str]) -> str:
    """One trial (module docstring); its outcome."""
    log = folder / "trial.mcap"
    log.unlink(missing_ok=True)
    host = subprocess.Popen([sys.executable, "-m", "qprender", "run", str(config),
                             "--duration", "120", "--log", str(log)], text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    if not _stepping(log, host):
        out, err = host.communicate(timeout=HANG_AFTER)
        return "not_started: " + (out + err).strip()[-300:]
    time.sleep(rng.uniform(0.0, 0.2))
    first, second = rng.choice(SIGNALS), rng.choice(SIGNALS)
    host.send_signal(first)
    time.sleep(rng.uniform(0.0, 0.005))
    if host.poll() is None:
        host.send_signal(second)
    try:
        out, err = host.communicate(timeout=HANG_AFTER)
    except subprocess.TimeoutExpired:
        where = _stacks(host.pid)
        host.kill()
        out, err = host.communicate()
        return f"hang: after {first.name}, {second.name}: {(out + err).strip()[-300:]}{where}"
    text = out + err
    if "Traceback" in text or host.returncode != 1 or "interrupted by" not in text:
        return f"other: exit {host.returncode}: {text.strip()[-300:]}"
    if "the device was sent zero force" not in text:
        return "missing_final_frame"
    return "ok"


def signal_trials(trials: int, path: str = "in-process", seed: int = 0) -> TrialsReport:
    rng = random.Random(seed)
    env = {**os.environ, "COLUMNS": "200", "PYTHONUNBUFFERED": "1"}
    outcomes: Counter[str] = Counter()
    failures: list[str] = []
    begin = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        emulator = None
        if path == "two-process":
            config = bench_folder(folder)
            emulator = subprocess.Popen([sys.executable, "-m", "qprender", "emulate",
                                         str(config)], stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, env=env)
            deadline = time.monotonic() + 60
            while not (folder / "slcan").exists():
                if emulator.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("the emulator did not start")
                time.sleep(0.05)
        else:
            config = devices_dir() / "index_finger" / "configs" / "grasp-force-space-can.yaml"
        try:
            for k in range(trials):
                outcome = trial(config, folder, rng, env)
                key = outcome.split(":")[0]
                outcomes[key] += 1
                if key != "ok":
                    failures.append(f"trial {k}: {outcome}")
                print(f"trial {k + 1}/{trials}: {key}", flush=True)
        finally:
            if emulator is not None:
                emulator.send_signal(signal.SIGINT)
                emulator.communicate(timeout=30)
    return TrialsReport(path, trials, dict(outcomes), time.monotonic() - begin,
                        os.getloadavg(), failures)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("trials", type=int)
    parser.add_argument("--path", choices=("in-process", "two-process"), default="in-process")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="write the report here")
    args = parser.parse_args(argv)
    return report_out(signal_trials(args.trials, args.path, args.seed), args.json)


if __name__ == "__main__":
    sys.exit(main())
