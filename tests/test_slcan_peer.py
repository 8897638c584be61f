"""The SLCAN adapter peer over a pseudo-terminal (qprender.can.slcan_peer): what the host
reads from it is what python-can's slcan parser can take, even when the host does not read."""

from __future__ import annotations

import os
import re
import select
from pathlib import Path

import can

from qprender.can.slcan_peer import FIFO_BYTES, PseudoTerminal, SlcanPeer

FRAME = re.compile(r"t([0-9A-F]{3})([0-8])([0-9A-F]*)")


def read_all(fd: int) -> bytes:
    data = b""
    while select.select([fd], [], [], 0.05)[0]:
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        data += chunk
    return data


def test_a_host_that_does_not_read_gets_whole_frames_only(tmp_path: Path) -> None:
    """The peer keeps sending while the host is busy: lines beyond the terminal's buffer and
    the adapter's FIFO are dropped whole, never torn (failed first: a partial write left a
    torn line, on which python-can's slcan parser raised ValueError in the host)."""
    with PseudoTerminal(tmp_path / "slcan") as pty:
        peer = SlcanPeer(pty.master)
        peer.is_open = True
        for k in range(5000):  # ~110 kB: far beyond the terminal's buffer
            peer.send(can.Message(arbitration_id=0x180, data=bytes([k % 256] * 7),
                                  is_extended_id=False))
        assert peer.dropped > 0
        first = read_all(pty.slave)
        peer.recv(timeout=0.0)  # the peer hands over what waited in its FIFO
        text = (first + read_all(pty.slave)).decode("ascii")
        lines = text.split("\r")
        assert lines[-1] == ""
        for line in lines[:-1]:
            match = FRAME.fullmatch(line)
            assert match is not None, line
            assert len(match.group(3)) == 2 * int(match.group(2)), line
        assert len(lines) - 1 + peer.dropped == 5000
        assert len(peer._pending) <= FIFO_BYTES
        peer.shutdown()
