"""The finger module's CAN protocol, read from its message database (``can.dbc``).

The DBC is the single source of frame layout: ids, lengths, signals, scales and ranges all
come from it, through cantools. A frame of node n (one node per finger, 1..``nodes``) has
the DBC's id + (n − 1); ``HOST_HEARTBEAT`` is one frame for all nodes.

Encoding never sends an unsafe number: a value that is NaN or inf is replaced by 0, every
value is clamped to its signal's range, and only then is the frame encoded with
``strict=True`` (cantools raises ``ValueError`` on NaN and silently wraps out-of-range
values without ``strict``). Decoding checks the id, the exact length and every signal's
range; a frame that fails is a :class:`ProtocolError` (a fault for the caller), never a
crash.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cantools
from cantools.database.can import Database, Message

from ..device import DeviceError

#: The messages the protocol needs, by name.
MESSAGES = ("HOST_HEARTBEAT", "COMMAND", "STATE", "PADS", "FAULT", "DEVICE_HEARTBEAT")
#: Messages sent once for all nodes (no node offset).
BROADCAST = frozenset({"HOST_HEARTBEAT"})


class Mode(enum.IntEnum):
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


class DeviceState(enum.IntEnum):
    """The ``state`` signal of ``DEVICE_HEARTBEAT``."""

    INIT = 0
    READY = 1
    RUNNING = 2
    FAULT = 3
    SAFE = 4


class ProtocolError(DeviceError):
    """A frame that cannot be trusted.

    Attributes:
        kind: ``unknown_id``, ``wrong_length``, ``out_of_range`` or ``undecodable``.
        frame_id: the frame's id.
    """

    def __init__(self, kind: str, frame_id: int, message: str) -> None:
        super().__init__(f"frame 0x{frame_id:03x}: {message}")
        self.kind, self.frame_id = kind, frame_id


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
        for name in MESSAGES:
            try:
                self._messages[name] = self.db.get_message_by_name(name)
            except KeyError:
                raise ValueError(f"{self.path}: message {name} is missing") from None
        self._by_id: dict[int, tuple[str, int]] = {}
        for name, msg in self._messages.items():
            for node in ([0] if name in BROADCAST else range(1, nodes + 1)):
                fid = msg.frame_id + (0 if node == 0 else node - 1)
                if fid in self._by_id:
                    raise ValueError(f"{self.path}: id 0x{fid:03x} of {name} node {node} "
                                     f"collides with {self._by_id[fid]}")
                self._by_id[fid] = (name, node)

    def message_of(self, frame_id: int) -> tuple[str, int]:
        """(message name, node) of a frame id; ``("", 0)`` for an id not in the database."""
        return self._by_id.get(frame_id, ("", 0))

    def message(self, name: str) -> Message:
        """The DBC message ``name``."""
        return self._messages[name]

    def frame_id(self, name: str, node: int = 0) -> int:
        """The id of message ``name`` for ``node`` (0 for broadcast messages)."""
        base = self._messages[name].frame_id
        if name in BROADCAST:
            return int(base)
        if not 1 <= node <= self.nodes:
            raise ValueError(f"node: must be in 1..{self.nodes} (got {node})")
        return int(base) + node - 1

    def encode(self, name: str, values: dict[str, float], node: int = 0
               ) -> tuple[int, bytes, list[str]]:
        """(id, data, clamped signals): NaN/inf become 0, every value is clamped to its
        signal's range, then ``encode(strict=True)``."""
        msg = self._messages[name]
        safe: dict[str, Any] = {}
        clamped: list[str] = []
        for sig in msg.signals:
            raw = values.get(sig.name, 0.0)
            v = float(raw)
            if not math.isfinite(v):
                v = 0.0
                clamped.append(sig.name)
            lo = sig.minimum if sig.minimum is not None else -math.inf
            hi = sig.maximum if sig.maximum is not None else math.inf
            if v < lo or v > hi:
                v = min(max(v, lo), hi)
                clamped.append(sig.name)
            if sig.scale == 1 and sig.offset == 0:
                v = round(v)
            else:  # snap to the signal's grid, inside the range
                steps = round((v - sig.offset) / sig.scale)
                v = steps * sig.scale + sig.offset
                eps = 1e-6 * abs(sig.scale)  # round-off, not a step off the grid
                if v > hi + eps:
                    v -= sig.scale
                if v < lo - eps:
                    v += sig.scale
            safe[sig.name] = v
        return self.frame_id(name, node), bytes(msg.encode(safe, strict=True)), clamped

    def decode(self, frame_id: int, data: bytes) -> Decoded:
        """Decode a received frame, or raise :class:`ProtocolError`."""
        if frame_id not in self._by_id:
            raise ProtocolError("unknown_id", frame_id, "not in the message database")
        name, node = self._by_id[frame_id]
        msg = self._messages[name]
        if len(data) != msg.length:
            raise ProtocolError("wrong_length", frame_id,
                                f"{name} has {msg.length} bytes, got {len(data)}")
        try:
            decoded = msg.decode(bytes(data), decode_choices=False, allow_truncated=False,
                                 allow_excess=False)
        except Exception as exc:  # cantools raises several types for bad data
            raise ProtocolError("undecodable", frame_id, f"{name}: {exc}") from None
        if not isinstance(decoded, dict):
            raise ProtocolError("undecodable", frame_id, f"{name}: not a plain message")
        values: dict[str, float] = {}
        for sig in msg.signals:
            raw = decoded[sig.name]
            if not isinstance(raw, int | float):  # choices are off, so this is a bug guard
                raise ProtocolError("undecodable", frame_id, f"{name}.{sig.name} = {raw!r}")
            v = float(raw)
            lo = sig.minimum if sig.minimum is not None else -math.inf
            hi = sig.maximum if sig.maximum is not None else math.inf
            tol = 0.5 * abs(sig.scale)
            if not (lo - tol <= v <= hi + tol):
                raise ProtocolError("out_of_range", frame_id,
                                    f"{name}.{sig.name} = {v:g} outside [{lo:g}, {hi:g}]")
            values[sig.name] = v
        return Decoded(name, node, values)


class CounterCheck(str, enum.Enum):
    FIRST = "first"
    OK = "ok"
    LOST = "lost"  #: frames were skipped (the count is in ``RollingCounter.lost``)
    REPEATED = "repeated"  #: the same counter again: a stale or duplicated frame


class RollingCounter:
    """Checks a modulo-``modulus`` rolling counter, frame by frame."""

    def __init__(self, modulus: int = 16) -> None:
        self.modulus = modulus
        self.last: int | None = None
        self.lost = 0
        self.repeated = 0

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
        self.lost += step - 1
        return CounterCheck.LOST
