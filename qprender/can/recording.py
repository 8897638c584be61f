"""Every CAN frame a host sends and receives, in a file python-can reads (``can.LogReader``,
``can.player``, ``can.viewer``): ``.blf``, ``.asc``, ``.log``, ``.csv``, ``.trc`` or
``.mf4`` by the name's suffix (python-can's ``can.Logger``).

`RecordedBus` is a python-can bus around the host's. It passes each frame on and
keeps a plain tuple of it; every `BATCH` frames the tuples go, pickled, down a pipe
to a writer *process* (``python -m qprender.can.recording PATH``) that builds the
messages and writes the file. A control period therefore never formats a message, never
writes a file and never waits for a thread holding the GIL (a writer thread in this
process cost the CAN demo's controller step +100 µs median); the pipe is written without
blocking, and what the writer cannot take in time is counted as dropped, never waited
for. Sent frames are stamped with the wall clock when sent and ``is_rx=False``; received
ones keep the interface's time stamp.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import pickle
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, BinaryIO

import can

log = logging.getLogger(__name__)

#: The suffixes python-can writes (``can.io.logger.MESSAGE_WRITERS``); ``.mf4`` also
#: needs asammdf installed.
CAN_LOG_SUFFIXES = (".asc", ".blf", ".csv", ".log", ".mf4", ".trc")
#: Frames kept before they are handed to the writer process (about 80 ms of the CAN demo).
BATCH = 256
#: Bytes waiting for the pipe beyond which new batches are dropped (a writer that stalls).
MAX_PENDING = 8 << 20
#: Seconds the writer process is given to write what it holds when the bus shuts down.
DRAIN_TIMEOUT = 30.0
#: A batch's length prefix on the pipe.
_LENGTH = struct.Struct("<I")

#: One frame as kept: time [s], id, extended, remote, error, dlc, data, received, channel.
Frame = tuple[float, int, bool, bool, bool, int, bytes, bool, Any]


def check_can_log(path: Path) -> None:
    """Refuse a name python-can cannot write.

    Raises:
        ValueError: its suffix is not one of `CAN_LOG_SUFFIXES`, or ``.mf4`` without
            asammdf.
    """
    suffix = path.suffix.lower()
    if suffix not in CAN_LOG_SUFFIXES:
        raise ValueError(f"{path.name}: python-can writes {', '.join(CAN_LOG_SUFFIXES)} "
                         f"(got {suffix or 'no suffix'})")
    if suffix == ".mf4" and importlib.util.find_spec("asammdf") is None:
        raise ValueError(f"{path.name}: .mf4 needs asammdf (pip install asammdf); .blf "
                         "and .asc need nothing more")


def _frame(msg: can.Message, timestamp: float, received: bool) -> Frame:
    return (timestamp, msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame,
            msg.is_error_frame, msg.dlc, bytes(msg.data), received, msg.channel)


def _message(frame: Frame) -> can.Message:
    t, arbitration_id, extended, remote, error, dlc, data, received, channel = frame
    return can.Message(timestamp=t, arbitration_id=arbitration_id, is_extended_id=extended,
                       is_remote_frame=remote, is_error_frame=error, dlc=dlc, data=data,
                       is_rx=received, channel=channel)


class RecordedBus(can.BusABC):
    """A bus that records every frame of ``bus`` to ``path`` (see the module docstring).

    Attributes:
        bus: the bus recorded.
        path: the file written.
        kept: frames handed to the writer process so far.
        dropped: frames dropped because the writer process could not keep up.
        recorded: frames in the file (known once the bus is shut down).
    """

    def __init__(self, bus: can.BusABC, path: str | Path) -> None:
        self._constructed = False  # BusABC's constructor resets the filters: not the bus's
        self.bus = bus
        self.path = Path(path)
        check_can_log(self.path)
        self.kept = self.dropped = 0
        self.recorded: int | None = None
        self._frames: list[Frame] = []
        self._pending = bytearray()
        self._writer = subprocess.Popen(
            [sys.executable, "-m", __name__, str(self.path)], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
        assert self._writer.stdin is not None
        self._pipe = self._writer.stdin.fileno()
        os.set_blocking(self._pipe, False)
        self.channel_info = f"{bus.channel_info} (recorded to {self.path})"
        super().__init__(channel=getattr(bus, "channel", None) or bus.channel_info)
        self._constructed = True
        log.info("recording every CAN frame to %s", self.path)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout)
        self._keep(_frame(msg, time.time(), False))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self.bus.recv(timeout)  # filtered by the bus recorded
        if msg is not None:
            self._keep(_frame(msg, msg.timestamp, True))
        return msg, True

    def set_filters(self, filters: Any = None) -> None:
        if self._constructed:
            self.bus.set_filters(filters)

    def flush_tx_buffer(self) -> None:
        self.bus.flush_tx_buffer()

    def _keep(self, frame: Frame) -> None:
        self._frames.append(frame)
        if len(self._frames) >= BATCH:
            self._hand_over()

    def _hand_over(self) -> None:
        """The frames kept, down the pipe without waiting: what the pipe does not take now
        waits in this process, up to `MAX_PENDING` bytes; past that a batch is
        dropped (and counted), never waited for."""
        frames, self._frames = self._frames, []
        if frames:
            if len(self._pending) > MAX_PENDING:
                self.dropped += len(frames)
            else:
                data = pickle.dumps(frames, protocol=pickle.HIGHEST_PROTOCOL)
                self._pending += _LENGTH.pack(len(data)) + data
                self.kept += len(frames)
        self._write_pending()

    def _write_pending(self) -> None:
        while self._pending:
            try:
                written = os.write(self._pipe, self._pending)
            except BlockingIOError:
                return
            except OSError as exc:  # the writer process is gone: keep nothing more
                if self.dropped == 0:
                    log.error("the CAN log's writer for %s failed: %s", self.path, exc)
                self.dropped += self.kept
                self.kept = 0
                self._pending.clear()
                return
            del self._pending[:written]

    def shutdown(self) -> None:
        """Shut the bus recorded down, then hand over what is kept and wait for the writer
        process to close the file."""
        if self._is_shutdown:
            return
        try:
            self.bus.shutdown()
        finally:
            super().shutdown()
            self._hand_over()
            os.set_blocking(self._pipe, True)
            self._write_pending()
            try:
                out, err = self._writer.communicate(timeout=DRAIN_TIMEOUT)
            except subprocess.TimeoutExpired:
                self._writer.kill()
                out, err = self._writer.communicate()
            text = out.decode().strip()
            self.recorded = int(text) if text.isdigit() else 0
            if self._writer.returncode != 0:
                log.error("the CAN log %s is incomplete: its writer ended with %s: %s",
                          self.path, self._writer.returncode, err.decode().strip())
            log.info("the CAN log %s holds %d frames%s", self.path, self.recorded,
                     f" ({self.dropped} dropped: the writer fell behind)"
                     if self.dropped else "")


def _read_exactly(stream: BinaryIO, size: int) -> bytes | None:
    data = stream.read(size)
    return data if len(data) == size else None


def write_frames(path: Path, stream: BinaryIO) -> int:
    """The writer process's work: batches of frames from ``stream`` (until it ends) into
    ``path``; returns the frames written."""
    written = 0
    with can.Logger(path) as writer:
        while (head := _read_exactly(stream, _LENGTH.size)) is not None:
            body = _read_exactly(stream, _LENGTH.unpack(head)[0])
            if body is None:
                break
            for frame in pickle.loads(body):  # from the parent process: trusted
                writer.on_message_received(_message(frame))
                written += 1
    return written


def main() -> None:
    """``python -m qprender.can.recording PATH``: the writer process. It ignores the stop
    signals (it ends when the host closes the pipe, after the last frame), and prints the
    number of frames written."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    print(write_frames(Path(sys.argv[1]), sys.stdin.buffer))


if __name__ == "__main__":
    main()
