"""The live view's cost to the control loop: the default run (one simulated finger,
ForceSpace on DAQP) paced in real time, at 500 Hz by default (at 1 kHz this 2-core
machine's paced runs miss deadlines in every way), three ways, in alternating rounds of
the same run: no log; the MCAP log; the log and the live view with a Foxglove client in
another process, subscribed to every channel.

Per way: the controller step's median and p99 (its own ``compute_time``: read to write),
the listeners' time per period (every listener of the step, the log and the live view's
hand-off among them: work done after the write, inside the period) median and p99, the
lateness p99 and the deadline misses. The client counts what it received.

Run as ``qprender bench --live SECONDS`` (SECONDS per way and round).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qprender.app import entry
from qprender.control.listener import Listener

#: The ways, in the order each round runs them.
WAYS = ("no log", "log", "log + live view")
#: The channels the client subscribes to (every one the run publishes).
TOPICS = ("/control", "/solver", "/safety", "/device", "/log", "/tf", "/scene")


@dataclass
class LiveRow:
    way: str
    steps: int
    step_median_us: float
    step_p99_us: float
    listeners_median_us: float
    listeners_p99_us: float
    lateness_p99_us: float
    deadline_misses: int
    received: int  #: messages the client received (the live view only)


class _Start(Listener):
    def __init__(self) -> None:
        self.t0 = 0.0

    def on_step(self, record: Any) -> None:
        self.t0 = time.perf_counter()


class _End(Listener):
    def __init__(self, start: _Start) -> None:
        self.start, self.times = start, []

    def on_step(self, record: Any) -> None:
        self.times.append(time.perf_counter() - self.start.t0)


def _client(port: int, seconds: float) -> subprocess.Popen[str]:
    """A Foxglove WebSocket client in its own process (this file, run as a script)."""
    return subprocess.Popen([sys.executable, __file__, str(port), str(seconds)],
                            stdout=subprocess.PIPE, text=True)


def _config(rate_hz: float, folder: Path) -> Path:
    """The default run at ``rate_hz``: a copy of it in ``folder``, its device named by its
    absolute path."""
    import yaml

    from qprender.resources import default_config

    source = default_config()
    data = yaml.safe_load(source.read_text(encoding="utf-8"))
    data["device"]["description"] = str((source.parent / data["device"]["description"])
                                        .resolve())
    data.setdefault("control", {})["rate_hz"] = rate_hz
    target = folder / "live-bench.yaml"
    target.write_text(yaml.safe_dump(data), encoding="utf-8")
    return target


def _one(way: str, config: Path, seconds: float, folder: Path) -> LiveRow:
    log = None if way == "no log" else folder / f"{way.replace(' ', '_')}.mcap"
    opened = entry.open_run(config, seconds, 0, log, realtime=True, force=True,
                            live=0 if way == "log + live view" else None)
    start = _Start()
    end = _End(start)
    opened.controller.listeners.insert(0, start)
    opened.controller.add_listener(end)
    client = None
    if opened.live is not None:
        client = _client(opened.live.port, seconds + 30.0)
        assert client.stdout is not None
        client.stdout.readline()  # "subscribed"
    result = entry.execute(opened)
    received = 0
    if client is not None:
        client.terminate()
        out, _ = client.communicate(timeout=30)
        received = int(out.split()[-1]) if out.split() else 0
    s = result.stats.summary()
    times = np.array(end.times) * 1e6
    return LiveRow(way, int(s["steps"]), s["compute_median_us"], s["compute_p99_us"],
                   float(np.median(times)), float(np.quantile(times, 0.99)),
                   s["lateness_p99_us"], int(s["deadline_misses"]), received)


def bench_live(seconds: float = 10.0, rounds: int = 2,
               rate_hz: float = 500.0) -> list[LiveRow]:
    """Each way ``rounds`` times, alternating, at ``rate_hz``; rows merged per way (steps,
    misses and the client's count summed, quantiles of each round averaged)."""
    rows: dict[str, list[LiveRow]] = {w: [] for w in WAYS}
    entry.run(None, 1.0, 0, realtime=False)  # compiled and loaded before the first round
    with tempfile.TemporaryDirectory() as tmp:
        config = _config(rate_hz, Path(tmp))
        for _ in range(rounds):
            for way in WAYS:
                rows[way].append(_one(way, config, seconds, Path(tmp)))
    out = []
    for way, runs in rows.items():
        mean = {k: float(np.mean([getattr(r, k) for r in runs]))
                for k in ("step_median_us", "step_p99_us", "listeners_median_us",
                          "listeners_p99_us", "lateness_p99_us")}
        out.append(LiveRow(way, sum(r.steps for r in runs), **mean,
                           deadline_misses=sum(r.deadline_misses for r in runs),
                           received=sum(r.received for r in runs)))
    return out


def to_json(rows: list[LiveRow]) -> str:
    return json.dumps([asdict(r) for r in rows], indent=2)


async def _receive(port: int, seconds: float, count: list[int]) -> None:
    """Subscribe to every channel and count the messages in ``count[0]``."""
    import asyncio

    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    async with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                       max_size=None) as ws:
        advertised: dict[str, int] = {}
        while not set(TOPICS) <= set(advertised):
            message = json.loads(await ws.recv())
            if message["op"] == "advertise":
                advertised.update({c["topic"]: c["id"] for c in message["channels"]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": k, "channelId": advertised[t]} for k, t in enumerate(TOPICS)]}))
        print("subscribed", flush=True)
        end = time.monotonic() + seconds
        try:
            while time.monotonic() < end:
                frame = await asyncio.wait_for(ws.recv(), timeout=max(end - time.monotonic(),
                                                                       0.01))
                count[0] += isinstance(frame, bytes)
        except (TimeoutError, ConnectionClosed):  # the run is over
            pass


if __name__ == "__main__":  # the client: python live.py PORT SECONDS
    import asyncio
    import signal

    received = [0]

    def _report(*_: object) -> None:
        print(received[0], flush=True)
        sys.exit(0)

    signal.signal(signal.SIGTERM, _report)
    asyncio.run(_receive(int(sys.argv[1]), float(sys.argv[2]), received))
    _report()
