"""The adapter side of an SLCAN (Lawicel) serial link, over a pseudo-terminal.

This is what a USB-CAN adapter does: the host opens the serial port with python-can's
``slcan`` interface and speaks ASCII lines ending in ``\\r``; the adapter answers the
configuration commands and relays frames. `SlcanPeer` plays the adapter *and* the
bus behind it, as a python-can ``BusABC``: a frame the host transmits (``tIIILDD…``) comes
out of `recv()`, and a frame sent here reaches the host as a ``t…`` line. With the
device emulator on it, the firmware runs in its own process, on its own clock, and the host
talks to it through exactly the code path it uses with a real adapter. No network is
involved: a pseudo-terminal is a pair of local file descriptors.

Like an adapter, the peer relays frames to the host only while the channel is open
(``O``/``L`` … ``C``), and drops them when the host does not read, counting them in
`SlcanPeer.dropped`. As an adapter's transmit FIFO, it drops whole lines only: a line
the terminal took in part is finished before anything else is written, and a new line is
dropped while `FIFO_BYTES` are still waiting, so the host never reads a torn frame.
Configuration commands are acknowledged with ``\\r`` (unknown ones with ``\\a``);
transmitted frames are not acknowledged, as with an adapter whose transmit acknowledgements
are off (python-can reads none).
"""

from __future__ import annotations

import contextlib
import os
import select
import time
import tty
from pathlib import Path
from typing import Any

import can

#: Lawicel bit-rate codes (S0–S8) python-can sends, and the rates they stand for [bit/s].
BITRATES = {"S0": 10_000, "S1": 20_000, "S2": 50_000, "S3": 100_000, "S4": 125_000,
            "S5": 250_000, "S6": 500_000, "S7": 750_000, "S8": 1_000_000}
#: The adapter's transmit FIFO [bytes]: lines waiting for the host beyond this are dropped.
FIFO_BYTES = 4096


class SlcanPeer(can.BusABC):
    """The adapter end of an SLCAN link on the file descriptor ``fd`` (a pty master).

    Args:
        fd: the descriptor to serve (made non-blocking; the caller keeps and closes it).
        channel: a name for python-can's ``channel_info``.
    """

    def __init__(self, fd: int, channel: str = "slcan-peer", **kwargs: Any) -> None:
        os.set_blocking(fd, False)
        self.fd = fd
        self.is_open = False
        self.bitrate: int | None = None
        self.dropped = 0
        self.malformed = 0
        self._buffer = bytearray()
        self._pending = bytearray()  # what the terminal has not taken yet (whole lines)
        self.channel_info = f"SLCAN adapter peer on fd {fd}"
        super().__init__(channel=channel, **kwargs)

    # --- python-can's bus interface ------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Relay a frame to the host (dropped while the channel is closed or full)."""
        if not self.is_open:
            self.dropped += 1
            return
        head = (f"T{msg.arbitration_id:08X}" if msg.is_extended_id
                else f"t{msg.arbitration_id:03X}")
        self._write(f"{head}{msg.dlc:d}{bytes(msg.data).hex().upper()}\r".encode())

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._flush()
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            msg = self._next_frame()
            if msg is not None:
                return msg, False
            remaining = None if deadline is None else max(deadline - time.monotonic(), 0.0)
            if not self._fill(remaining):
                return None, False

    def shutdown(self) -> None:
        super().shutdown()

    # --- the line protocol ---------------------------------------------------------------
    def _fill(self, timeout: float | None) -> bool:
        """Read what the host wrote; False when nothing came within ``timeout``."""
        ready, _, _ = select.select([self.fd], [], [], timeout)
        if not ready:
            return False
        try:
            data = os.read(self.fd, 4096)
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:  # EIO: no process has the terminal open (the host is gone)
            if timeout:
                time.sleep(min(timeout, 0.001))
            return False
        self._buffer.extend(data)
        return bool(data)

    def _next_frame(self) -> can.Message | None:
        while (end := self._buffer.find(b"\r")) >= 0:
            line = self._buffer[:end].decode("ascii", "replace")
            del self._buffer[:end + 1]
            msg = self._handle(line)
            if msg is not None:
                return msg
        return None

    def _handle(self, line: str) -> can.Message | None:
        if not line:
            return None
        kind = line[0]
        if kind in "tT":
            return self._frame(line, extended=kind == "T")
        if kind in "OL":
            self.is_open = True
        elif kind == "C":
            self.is_open = False
        elif line in BITRATES:
            self.bitrate = BITRATES[line]
        elif kind == "V":
            self._write(b"V1013\r")
            return None
        elif kind == "v":
            self._write(b"vqprender\r")
            return None
        elif kind not in "sFZXW":
            self._write(b"\a")
            return None
        self._write(b"\r")
        return None

    def _frame(self, line: str, extended: bool) -> can.Message | None:
        width = 8 if extended else 3
        try:
            frame_id = int(line[1:1 + width], 16)
            dlc = int(line[1 + width])
            data = bytes.fromhex(line[2 + width:2 + width + 2 * dlc])
        except (ValueError, IndexError):
            self.malformed += 1
            return None
        if len(data) != dlc or dlc > 8:
            self.malformed += 1
            return None
        return can.Message(arbitration_id=frame_id, is_extended_id=extended, data=data,
                           timestamp=time.time(), channel=self.channel_info)

    def _write(self, line: bytes) -> None:
        """Queue one whole line for the host, or drop it whole when the FIFO is full."""
        self._flush()
        if len(self._pending) + len(line) > FIFO_BYTES:
            self.dropped += 1  # the host does not read: like an adapter's full buffer
            return
        self._pending.extend(line)
        self._flush()

    def _flush(self) -> None:
        """Hand the terminal what it takes of the queued lines (possibly part of one: the
        rest goes first next time, so a line is never torn)."""
        if not self._pending:
            return
        try:
            written = os.write(self.fd, self._pending)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # EIO: no process has the terminal open: nobody to relay to
            self.dropped += self._pending.count(b"\r")
            self._pending.clear()
            return
        del self._pending[:written]


class PseudoTerminal:
    """A pseudo-terminal for an SLCAN link, its host end reachable at ``link``.

    The host end is put in raw mode (no echo, no line editing) and kept open here, so that
    its settings survive the host process closing and reopening it. ``link`` is a symbolic
    link to the terminal's device (``/dev/pts/N``), the ``channel`` of the host's config.
    """

    def __init__(self, link: str | Path) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.link = Path(link)
        self.link.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(FileNotFoundError):
            self.link.unlink()
        self.link.symlink_to(self.path)

    def close(self) -> None:
        """Remove the link and close both ends (idempotent)."""
        if self.link.is_symlink() and os.readlink(self.link) == self.path:
            self.link.unlink()
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        self.master = self.slave = -1

    def __enter__(self) -> PseudoTerminal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
