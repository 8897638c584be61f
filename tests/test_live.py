"""The live view: the run's channels over Foxglove's WebSocket protocol on 127.0.0.1, as a
WebSocket client sees them; a client that drops or stalls never reaches the loop; the
shipped layout is the layout the code builds."""

from __future__ import annotations

import asyncio
import itertools
import json
import struct
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from qprender.app import entry
from qprender.app.layout import LAYOUT_FILE, layout_json
from qprender.app.live import RATE
from qprender.errors import LiveViewError

ROOT = Path(__file__).resolve().parents[1]
#: Foxglove's WebSocket subprotocol and its message-data opcode
SUBPROTOCOL, MESSAGE_DATA = "foxglove.sdk.v1", 1
#: How long a client may take to see what it waits for, on a loaded machine [s]
PATIENCE = 30.0


class Client(threading.Thread):
    """A Foxglove WebSocket client on its own thread: records the advertised channels,
    subscribes to ``topics``, keeps each message's (topic, log time, JSON payload); with
    ``drop_after`` it closes its connection after that many; with ``stall`` it subscribes
    and never reads again."""

    def __init__(self, port: int, topics: tuple[str, ...], drop_after: int | None = None,
                 stall: bool = False) -> None:
        super().__init__(daemon=True)
        self.port, self.topics, self.drop_after, self.stall = port, topics, drop_after, stall
        self.advertised: dict[str, dict[str, Any]] = {}
        self.messages: list[tuple[str, int, Any]] = []
        self.subscribed = threading.Event()
        self.done = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            asyncio.run(self._run())
        except BaseException as exc:  # reported to the test
            self.error = exc
        finally:
            self.subscribed.set()
            self.done.set()

    async def _run(self) -> None:
        from websockets.asyncio.client import connect

        async with connect(f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL],
                           max_size=None) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            while not set(self.topics) <= set(self.advertised):
                message = json.loads(await ws.recv())
                if message["op"] == "advertise":
                    self.advertised.update({c["topic"]: c for c in message["channels"]})
            ids = {k: self.advertised[t]["id"] for k, t in enumerate(self.topics)}
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": k, "channelId": c} for k, c in ids.items()]}))
            self.subscribed.set()
            if self.stall:
                await asyncio.sleep(PATIENCE)
                return
            while self.drop_after is None or len(self.messages) < self.drop_after:
                frame = await ws.recv()
                if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                    _, sub, log_time = struct.unpack_from("<BIQ", frame)
                    topic = self.topics[sub]
                    data = frame[13:]
                    payload = json.loads(data) if topic in ("/control", "/solver") else data
                    self.messages.append((topic, log_time, payload))
                    if self.drop_after is None and len(self.messages) >= 50:
                        return


def _open(tmp_path: Path, log: bool = True) -> entry.OpenRun:
    return entry.open_run(None, 5.0, 0, tmp_path / "run.mcap" if log else None, live=0,
                          records=True)


def _step_until(opened: entry.OpenRun, done: threading.Event, at_most: int = 5000) -> int:
    """Step the loop (simulated clock) until ``done`` or ``at_most`` steps."""
    controller = opened.controller
    steps = 0
    deadline = time.monotonic() + PATIENCE
    while not done.is_set() and steps < at_most and time.monotonic() < deadline:
        controller.step()
        steps += 1
        time.sleep(0.0005)  # the server's threads get the GIL
    return steps


def test_a_client_sees_every_channel_and_the_steps_values(tmp_path: Path) -> None:
    opened = _open(tmp_path)
    controller = opened.controller
    assert opened.live is not None
    controller.start()
    client = Client(opened.live.port, ("/control", "/scene"))
    client.start()
    assert client.subscribed.wait(PATIENCE) and client.error is None, client.error
    _step_until(opened, client.done)
    opened.stack.close()
    controller.stop_listeners()
    assert client.done.wait(PATIENCE) and client.error is None, client.error
    assert {"/control", "/solver", "/safety", "/device", "/log", "/tf",
            "/scene"} <= set(client.advertised)
    assert client.advertised["/scene"]["schemaName"] == "foxglove.SceneUpdate"
    assert client.advertised["/log"]["schemaName"] == "foxglove.Log"
    control = [(t, p) for topic, t, p in client.messages if topic == "/control"]
    assert len(control) >= 10
    assert any(topic == "/scene" for topic, _, _ in client.messages)
    records = {r.t: r for r in controller.records}
    for _, payload in control:  # each message is its step's, value for value
        record = records[payload["t"]]
        assert payload["x"] == pytest.approx(list(record.x), abs=0.0)
        assert payload["command"] == pytest.approx(list(record.command.value), abs=0.0)
    times = [t for t, _ in control]
    assert times == sorted(times)
    device_times = [p["t"] for _, p in control]  # at the view's rate, not every step
    assert min(b - a for a, b in itertools.pairwise(device_times)) >= 1.0 / RATE - 1e-9


@pytest.mark.parametrize("kind", ["drops", "stalls"])
def test_a_client_that_drops_or_stalls_never_stops_the_loop(tmp_path: Path,
                                                            kind: str) -> None:
    """The loop runs its steps and the log keeps every one, whatever the client does
    (a stalled client's queue drops its oldest messages)."""
    from qprender.app.log import read_log

    opened = _open(tmp_path)
    controller = opened.controller
    assert opened.live is not None
    controller.start()
    client = Client(opened.live.port, ("/control", "/solver", "/scene"),
                    drop_after=20 if kind == "drops" else None, stall=kind == "stalls")
    client.start()
    assert client.subscribed.wait(PATIENCE) and client.error is None, client.error
    steps = 3000
    for _ in range(steps):
        controller.step()
    opened.stack.close()
    controller.stop_listeners()
    assert client.error is None, client.error
    assert len(controller.records or []) == steps
    assert not controller.safety.events  # no fault came of it
    assert read_log(tmp_path / "run.mcap").steps == steps


def test_a_port_in_use_is_an_error_before_the_first_period(tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(LiveViewError, match=r"cannot listen on 127\.0\.0\.1"):
            entry.open_run(None, 1.0, 0, tmp_path / "run.mcap", live=s.getsockname()[1])
    assert not (tmp_path / "run.mcap").exists()  # it would have held no step


def test_the_shipped_layout_is_the_layout_the_code_builds() -> None:
    """Regenerate with ``python -m qprender.app.layout``."""
    shipped = (ROOT / LAYOUT_FILE).read_text(encoding="utf-8")
    assert shipped == layout_json()
    panels = json.dumps(json.loads(shipped))
    for needed in ('"panelType": "ThreeDee"', '"/scene"', '"topicToRender": "/log"',
                   "/control.x[:]", "/control.gamma_r[:]", "/solver.compute_time_us"):
        assert needed in panels, needed
