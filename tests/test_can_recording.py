"""The CAN log (qprender.can.recording): every frame a host sends and receives, in a file
python-can reads back (can.LogReader) and replays (can.MessageSync, as can.player does),
written by a thread of its own."""

from __future__ import annotations

from pathlib import Path

import can
import pytest
from typer.testing import CliRunner

from qprender.app.cli import app
from qprender.can import Protocol
from qprender.can.device import open_bus
from qprender.can.recording import CAN_LOG_SUFFIXES, RecordedBus, check_can_log

from .helpers import FINGER_CONFIGS, FINGER_DBC

#: python-can's text formats that keep the direction of a frame (Rx/Tx)
DIRECTED = (".asc", ".blf", ".trc")
WRITABLE = [s for s in CAN_LOG_SUFFIXES if s != ".mf4"]  # .mf4 needs asammdf


def frames(n: int, base: int) -> list[can.Message]:
    return [can.Message(arbitration_id=base + i % 4, data=bytes([i % 256, 7, i // 256]),
                        is_extended_id=False) for i in range(n)]


@pytest.mark.parametrize("suffix", WRITABLE)
def test_every_frame_sent_and_received_is_read_back(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"frames{suffix}"
    peer = open_bus("virtual", "recording", 1_000_000)
    recorded = RecordedBus(open_bus("virtual", "recording", 1_000_000), path)
    try:
        sent, came = frames(30, 0x100), frames(20, 0x200)
        for a, b in zip(sent, came + [None] * 10, strict=True):
            recorded.send(a)
            if b is not None:
                peer.send(b)
                assert recorded.recv(timeout=1.0) is not None
    finally:
        recorded.shutdown()
        peer.shutdown()
    assert recorded.recorded == 50 and recorded.dropped == 0
    back = list(can.LogReader(path))
    assert sorted((m.arbitration_id, bytes(m.data)) for m in back) == \
        sorted((m.arbitration_id, bytes(m.data)) for m in sent + came)
    if suffix in DIRECTED:
        assert {m.arbitration_id for m in back if m.is_rx} == {0x200, 0x201, 0x202, 0x203}
        assert {m.arbitration_id for m in back if not m.is_rx} == {0x100, 0x101, 0x102, 0x103}
    stamps = [m.timestamp for m in back]
    assert stamps == sorted(stamps) or suffix == ".csv"  # one clock, in order


def test_a_recorded_run_replays_onto_a_bus(tmp_path: Path) -> None:
    """The CAN demo run with --can-log: its frames decode with the message database (the
    host's commands as Tx, the firmware's state as Rx, the final frame disabled), and
    replayed as can.player replays them, a listener gets the same frames in order."""
    path = tmp_path / "run.blf"
    config = FINGER_CONFIGS / "grasp-force-space-can.yaml"
    result = CliRunner().invoke(app, ["run", str(config), "--duration", "0.2", "--no-log",
                                      "--can-log", str(path)])
    assert result.exit_code == 0, result.output
    protocol = Protocol(FINGER_DBC)
    back = list(can.LogReader(path))
    commands = [protocol.decode(m.arbitration_id, bytes(m.data)) for m in back
                if m.arbitration_id == 0x100]
    assert len(commands) >= 200 and all(not m.is_rx for m in back
                                        if m.arbitration_id == 0x100)
    assert commands[-1].values["enable"] == 0  # the final disable frame is in the log
    assert any(m.is_rx for m in back)  # the firmware's frames
    player = open_bus("virtual", "replay", 1_000_000)
    listener = open_bus("virtual", "replay", 1_000_000)
    try:
        for msg in can.MessageSync(can.LogReader(path), timestamps=False):
            player.send(msg)
        replayed = []
        while (msg := listener.recv(timeout=0.0)) is not None:
            replayed.append((msg.arbitration_id, bytes(msg.data)))
    finally:
        player.shutdown()
        listener.shutdown()
    assert replayed == [(m.arbitration_id, bytes(m.data)) for m in back]
    again = CliRunner().invoke(app, ["run", str(config), "--duration", "0.1", "--no-log",
                                     "--can-log", str(path)])
    assert again.exit_code == 2 and "--can-log" in again.output and "exists" in again.output


def test_a_name_python_can_cannot_write_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"frames\.mcap: python-can writes \.asc, \.blf"):
        check_can_log(tmp_path / "frames.mcap")
    result = CliRunner().invoke(app, ["run", "index_finger/grasp-force-space-can",
                                      "--can-log", str(tmp_path / "frames.mcap")])
    assert result.exit_code == 2 and "device.can_log" in result.output, result.output


def test_filters_reach_the_bus_recorded(tmp_path: Path) -> None:
    inner = open_bus("virtual", "filters", 1_000_000)
    recorded = RecordedBus(inner, tmp_path / "f.asc")
    try:
        recorded.set_filters([{"can_id": 0x100, "can_mask": 0x7FF}])
        assert inner.filters == [{"can_id": 0x100, "can_mask": 0x7FF}]
    finally:
        recorded.shutdown()
    assert inner._is_shutdown


def test_a_stalled_writer_costs_frames_never_a_wait(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """The writer process stopped (SIGSTOP: a disk that stalls): the pipe fills, later
    batches are dropped and counted, sending goes on; the file holds what was kept."""
    import os
    import signal

    from qprender.can import recording

    monkeypatch.setattr(recording, "MAX_PENDING", 0)
    peer = open_bus("virtual", "stalled", 1_000_000)
    recorded = RecordedBus(open_bus("virtual", "stalled", 1_000_000), tmp_path / "s.blf")
    os.kill(recorded._writer.pid, signal.SIGSTOP)
    try:
        for msg in frames(40 * recording.BATCH, 0x100):
            recorded.send(msg)
    finally:
        os.kill(recorded._writer.pid, signal.SIGCONT)
        recorded.shutdown()
        peer.shutdown()
    assert recorded.dropped > 0 and recorded.kept + recorded.dropped == 40 * recording.BATCH
    assert recorded.recorded == recorded.kept == len(list(can.LogReader(tmp_path / "s.blf")))
