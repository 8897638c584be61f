"""The finger module's CAN protocol, read from its message database (``can.dbc``).

The DBC is the single source of frame layout: ids, lengths, signals, scales and ranges all
come from it, through cantools, compiled at load into [`codec`][qprender.can.codec] layouts
(no cantools call and no dict per frame on the hot path: `Protocol.pack()` and
`Protocol.unpack()`). A frame of node n (one node per finger, 1..``nodes``) has the
DBC's id + (n − 1); ``HOST_HEARTBEAT`` and ``HOST_IDENTITY`` are one frame for all nodes.

The database is traced: `Protocol.identity` holds its ``VERSION``, a CRC-32 of that
string and of its layout (every message's id, length and signals with their bits, scales
and ranges; comments aside), and the SHA-256 of the file. Host and firmware exchange the two
CRCs in the handshake (``HOST_IDENTITY``, ``DEVICE_IDENTITY``, whose own layout is fixed so
that any two databases can be compared) and refuse to arm on a mismatch.

Encoding never sends an unsafe number: a value that is NaN or inf is replaced by 0, every
value is clamped to its signal's range and snapped to its grid, so nothing out of range is
ever on the wire. Decoding checks the id, the exact length and every signal's range; a frame
that fails is a `ProtocolError` (a fault for the caller), never a crash.
"""

from __future__ import annotations

import enum
import hashlib
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cantools
from cantools.database.can import Database, Message

from ..errors import ProtocolError as ProtocolError  # defined in the one hierarchy, used here
from .codec import MessageLayout

#: The messages the protocol needs, by name.
MESSAGES = ("HOST_HEARTBEAT", "COMMAND", "STATE", "PADS", "FAULT", "DEVICE_HEARTBEAT",
            "HOST_IDENTITY", "DEVICE_IDENTITY")
#: Messages sent once for all nodes (no node offset).
BROADCAST = frozenset({"HOST_HEARTBEAT", "HOST_IDENTITY"})
#: The identity messages, fixed whatever the database's version: their id, and their
#: signals as (name, start bit, bits), unsigned, scale 1, offset 0, in 8 bytes.
IDENTITY_IDS = {"HOST_IDENTITY": 0x7E0, "DEVICE_IDENTITY": 0x7F0}
IDENTITY_SIGNALS = (("version_hash", 0, 32), ("layout_hash", 32, 32))


class FrameMode(enum.IntEnum):
    """The ``mode`` signal of ``COMMAND``."""

    DISABLED = 0
    FORCE = 1
    PWM = 2


class FaultCode(enum.IntEnum):
    """The ``code`` signal of ``FAULT``: why a finger went to its safe state."""

    HOST_HEARTBEAT_TIMEOUT = 1
    COMMAND_OUT_OF_RANGE = 2
    COMMAND_COUNTER = 3
    SENSOR_FAULT = 4
    NEVER_ARMED = 5
    DATABASE_MISMATCH = 6


class DeviceState(enum.IntEnum):
    """The ``state`` signal of ``DEVICE_HEARTBEAT``."""

    INIT = 0
    READY = 1
    RUNNING = 2
    FAULT = 3
    SAFE = 4




@dataclass(frozen=True)
class DatabaseIdentity:
    """What identifies a message database.

    Attributes:
        version: its ``VERSION`` string.
        version_hash: CRC-32 of ``version`` (UTF-8).
        layout_hash: CRC-32 of its layout: every message's id, name, length and signals
            (start, bits, byte order, sign, scale, offset, range, unit), comments aside.
        sha256: of the file's bytes.
    """

    version: str
    version_hash: int
    layout_hash: int
    sha256: str

    def matches(self, version_hash: float, layout_hash: float) -> bool:
        """True when another side's two CRCs are this database's."""
        return int(version_hash) == self.version_hash and int(layout_hash) == self.layout_hash

    def describe(self) -> str:
        """``'<VERSION>' (version <crc>, layout <crc>)``."""
        return f"{self.version!r} (version {self.version_hash:08x}, layout {self.layout_hash:08x})"


def layout_text(db: Database) -> str:
    """The layout of ``db`` as canonical text (what `DatabaseIdentity.layout_hash`
    hashes): messages by id, signals by start bit."""
    lines = []
    for msg in sorted(db.messages, key=lambda m: m.frame_id):
        lines.append(f"{msg.frame_id:x} {msg.name} {msg.length}")
        for s in sorted(msg.signals, key=lambda s: s.start):
            lines.append(f" {s.name} {s.start} {s.length} {s.byte_order} {s.is_signed} "
                         f"{s.scale!r} {s.offset!r} {s.minimum!r} {s.maximum!r} {s.unit}")
    return "\n".join(lines)


def _check_identity_message(path: Path, name: str, msg: Message) -> None:
    signals = sorted((str(s.name), int(s.start), int(s.length)) for s in msg.signals)
    plain = all(not s.is_signed and s.scale == 1 and s.offset == 0 for s in msg.signals)
    if (msg.frame_id != IDENTITY_IDS[name] or msg.length != 8 or not plain
            or signals != sorted(IDENTITY_SIGNALS)):
        fields = ", ".join(f"{n} {a}|{b}" for n, a, b in IDENTITY_SIGNALS)
        raise ValueError(f"{path}: {name} must be id 0x{IDENTITY_IDS[name]:03x}, 8 bytes, "
                         f"{fields} (unsigned, scale 1): host and firmware compare their "
                         "databases with it, so its layout is the same in every version")


@dataclass(frozen=True)
class Decoded:
    """A decoded frame: message name, node (0 for broadcast), signal values (SI)."""

    name: str
    node: int
    values: dict[str, float]


class Protocol:
    """Encode and decode the finger module's frames.

    Args:
        dbc: path of the message database.
        nodes: number of fingers on the bus (node ids 1..nodes).
    """

    def __init__(self, dbc: str | Path, nodes: int = 1) -> None:
        if not 1 <= nodes <= 16:
            raise ValueError(f"nodes: must be in 1..16 (got {nodes})")
        self.path = Path(dbc)
        self.db: Database = cantools.database.load_file(str(self.path))  # type: ignore[assignment]
        self.nodes = nodes
        self._messages: dict[str, Message] = {}
        self._layouts: dict[str, MessageLayout] = {}
        for name in MESSAGES:
            try:
                self._messages[name] = self.db.get_message_by_name(name)
            except KeyError:
                raise ValueError(f"{self.path}: message {name} is missing") from None
            try:
                self._layouts[name] = MessageLayout(self._messages[name])
            except ValueError as exc:
                raise ValueError(f"{self.path}: {exc}") from None
        for name in IDENTITY_IDS:
            _check_identity_message(self.path, name, self._messages[name])
        version = str(self.db.version or "")
        #: what identifies this database (compared with the firmware's when arming)
        self.identity = DatabaseIdentity(
            version, zlib.crc32(version.encode()), zlib.crc32(layout_text(self.db).encode()),
            hashlib.sha256(self.path.read_bytes()).hexdigest())
        self._by_id: dict[int, tuple[str, int, MessageLayout]] = {}
        for name, msg in self._messages.items():
            for node in ([0] if name in BROADCAST else range(1, nodes + 1)):
                fid = msg.frame_id + (0 if node == 0 else node - 1)
                if fid in self._by_id:
                    raise ValueError(f"{self.path}: id 0x{fid:03x} of {name} node {node} "
                                     f"collides with {self._by_id[fid][:2]}")
                self._by_id[fid] = (name, node, self._layouts[name])
        self._ids = {(name, node): fid for fid, (name, node, _) in self._by_id.items()}

    def message_of(self, frame_id: int) -> tuple[str, int]:
        """(message name, node) of a frame id; ``("", 0)`` for an id not in the database."""
        entry = self._by_id.get(frame_id)
        return ("", 0) if entry is None else (entry[0], entry[1])

    def message(self, name: str) -> Message:
        """The DBC message ``name``."""
        return self._messages[name]

    def layout(self, name: str) -> MessageLayout:
        """The compiled layout of message ``name`` (its signal order and positions)."""
        return self._layouts[name]

    def frame_id(self, name: str, node: int = 0) -> int:
        """The id of message ``name`` for ``node`` (0 for broadcast messages)."""
        base = self._messages[name].frame_id
        if name in BROADCAST:
            return int(base)
        if not 1 <= node <= self.nodes:
            raise ValueError(f"node: must be in 1..{self.nodes} (got {node})")
        return int(base) + node - 1

    def pack(self, name: str, values: Sequence[float], node: int = 0) -> tuple[int, bytes]:
        """(id, data) of message ``name`` with ``values`` in the layout's signal order
        (`layout()`), under the encoding rules of the module docstring."""
        fid = self._ids.get((name, 0 if name in BROADCAST else node))
        if fid is None:
            fid = self.frame_id(name, node)  # raises for a bad node or name
        return fid, self._layouts[name].encode(values)[0]

    def encode(self, name: str, values: dict[str, float], node: int = 0
               ) -> tuple[int, bytes, list[str]]:
        """(id, data, clamped signals) from signal values by name (a missing one is 0):
        NaN/inf become 0, every value is clamped to its signal's range and snapped to its
        grid."""
        layout = self._layouts[name]
        data, clamped = layout.encode([values.get(n, 0.0) for n in layout.names])
        names = [n for i, n in enumerate(layout.names) if clamped >> i & 1]
        return self.frame_id(name, node), data, names

    def unpack(self, frame_id: int, data: bytes | bytearray
               ) -> tuple[str, int, tuple[float, ...]]:
        """(message name, node, values in the layout's signal order) of a received frame,
        or raise `ProtocolError`."""
        entry = self._by_id.get(frame_id)
        if entry is None:
            raise ProtocolError("unknown_id", frame_id, "not in the message database")
        name, node, layout = entry
        if len(data) != layout.length:
            raise ProtocolError("wrong_length", frame_id,
                                f"{name} has {layout.length} bytes, got {len(data)}")
        values = layout.decode(data)
        if isinstance(values, int):
            sig = layout.signals[values]
            raise ProtocolError("out_of_range", frame_id,
                                f"{name}.{sig.name} outside [{sig.minimum:g}, "
                                f"{sig.maximum:g}]")
        return name, node, values

    def decode(self, frame_id: int, data: bytes | bytearray) -> Decoded:
        """Decode a received frame into values by name, or raise `ProtocolError`."""
        name, node, values = self.unpack(frame_id, data)
        return Decoded(name, node, dict(zip(self._layouts[name].names, values, strict=True)))


class CounterCheck(str, enum.Enum):
    FIRST = "first"
    OK = "ok"
    LOST = "lost"  #: frames were skipped (the count is in ``RollingCounter.lost``)
    REPEATED = "repeated"  #: the same counter again: a stale or duplicated frame
    BACKWARD = "backward"  #: the counter went back: a replayed frame, or a second source


class RollingCounter:
    """Checks a modulo-``modulus`` rolling counter, frame by frame.

    A step of 1 is ok; 2 … ``modulus // 2`` is a gap (frames lost); 0 a repeat; more than
    half the modulus forward is read as a step back (a replayed frame, a second sender
    interleaving its own count). With 4 bits a step back of up to 7 is told from a gap.
    """

    def __init__(self, modulus: int = 16) -> None:
        self.modulus = modulus
        self.last: int | None = None
        self.lost = 0
        self.repeated = 0
        self.backward = 0

    def check(self, value: int) -> CounterCheck:
        v = int(value) % self.modulus
        if self.last is None:
            self.last = v
            return CounterCheck.FIRST
        step = (v - self.last) % self.modulus
        if step == 0:
            self.repeated += 1
            return CounterCheck.REPEATED
        self.last = v
        if step == 1:
            return CounterCheck.OK
        if step > self.modulus // 2:
            self.backward += 1
            return CounterCheck.BACKWARD
        self.lost += step - 1
        return CounterCheck.LOST
