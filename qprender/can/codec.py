"""Frame layouts compiled from the message database: encode and decode without cantools on
the hot path.

At load, each DBC message becomes a `MessageLayout`: per signal its start bit, bit
length, sign, scale, offset and range, and the mask and integer bounds that follow, all read
from the cantools database (which stays the one source of the layout). A frame is then one
little-endian integer: encoding shifts each signal's raw value into it, decoding masks it
out. The rules are those of `Protocol` (its docstring):
NaN/inf become 0, a value is clamped to its signal's range and snapped to its grid, nothing
out of range is ever encoded; a decoded value outside its range (by more than half a step)
is refused. ``tests/test_can_protocol.py`` compares both directions with cantools, byte for
byte, on random, edge and out-of-range values.

Only plain little-endian integer signals are compiled (what a fixed-layout device DBC
holds); a message with big-endian, floating-point or multiplexed signals is refused at
load with the signal named.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from cantools.database.can import Message


@dataclass(frozen=True)
class SignalLayout:
    """One signal's place and scaling in a frame."""

    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1

    @property
    def integer(self) -> bool:
        """Scale 1 and offset 0: the raw value is the physical one."""
        return self.scale == 1 and self.offset == 0


class MessageLayout:
    """The compiled layout of one message: `encode()` and `decode()` in signal
    order (`names`; `index()` gives a signal's position)."""

    def __init__(self, message: Message) -> None:
        if message.is_multiplexed():
            raise ValueError(f"message {message.name}: multiplexed messages are not supported")
        self.name = str(message.name)
        self.frame_id = int(message.frame_id)
        self.length = int(message.length)
        signals = []
        for sig in message.signals:
            where = f"signal {message.name}.{sig.name}"
            if sig.byte_order != "little_endian":
                raise ValueError(f"{where}: only little-endian signals are supported")
            if sig.is_float:
                raise ValueError(f"{where}: floating-point signals are not supported")
            if sig.start + sig.length > 8 * self.length:
                raise ValueError(f"{where}: bits {sig.start}..{sig.start + sig.length - 1} "
                                 f"do not fit {self.length} bytes")
            scale, offset = float(sig.scale), float(sig.offset)
            if scale == 0 or not (math.isfinite(scale) and math.isfinite(offset)):
                raise ValueError(f"{where}: scale {scale:g} and offset {offset:g} must be "
                                 "finite, the scale non-zero")
            raw_lo, raw_hi = ((-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1)
                              if sig.is_signed else (0, (1 << sig.length) - 1))
            ends = sorted((raw_lo * scale + offset, raw_hi * scale + offset))
            lo = ends[0] if sig.minimum is None else float(sig.minimum)
            hi = ends[1] if sig.maximum is None else float(sig.maximum)
            if not (ends[0] - 1e-9 * abs(scale) <= lo <= hi <= ends[1] + 1e-9 * abs(scale)):
                raise ValueError(f"{where}: range [{lo:g}, {hi:g}] does not fit its "
                                 f"{sig.length} bits ([{ends[0]:g}, {ends[1]:g}])")
            signals.append(SignalLayout(
                str(sig.name), int(sig.start), int(sig.length), bool(sig.is_signed),
                scale, offset, lo, hi))
        self.signals = tuple(signals)
        self.names = tuple(s.name for s in signals)
        self._index = {s.name: i for i, s in enumerate(signals)}
        # what the loops read, as flat tuples
        self._enc = tuple((s.start, s.mask, s.scale, s.offset, s.minimum, s.maximum,
                           s.integer, 1e-6 * abs(s.scale)) for s in signals)
        self._dec = tuple((s.start, s.mask, s.signed, 1 << (s.length - 1), 1 << s.length,
                           s.scale, s.offset, s.minimum - 0.5 * abs(s.scale),
                           s.maximum + 0.5 * abs(s.scale)) for s in signals)

    def index(self, name: str) -> int:
        """The position of signal ``name`` in `names`."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"message {self.name} has no signal {name!r} (it has "
                           f"{', '.join(self.names)})") from None

    def encode(self, values: Sequence[float]) -> tuple[bytes, int]:
        """The frame's data for ``values`` (one per signal, in `names` order), and a
        bit set of the signals that were not finite or out of range (bit i for signal i)."""
        word = 0
        clamped = 0
        for i, (start, mask, scale, offset, lo, hi, integer, eps) in enumerate(self._enc):
            v = float(values[i])
            if not math.isfinite(v):
                v = 0.0
                clamped |= 1 << i
            if v < lo or v > hi:
                v = lo if v < lo else hi
                clamped |= 1 << i
            if integer:
                raw = round(v)
            else:  # snap to the signal's grid, inside the range
                raw = round((v - offset) / scale)
                snapped = raw * scale + offset
                if snapped > hi + eps:
                    raw -= 1
                    snapped -= scale
                if snapped < lo - eps:
                    raw += 1
            word |= (raw & mask) << start
        return word.to_bytes(self.length, "little"), clamped

    def decode(self, data: bytes | bytearray) -> tuple[float, ...] | int:
        """The signal values of a frame of the right length, in `names` order; or,
        when one is out of its range, the index of the first such signal."""
        word = int.from_bytes(data, "little")
        out = []
        for i, (start, mask, signed, sign_bit, span, scale, offset, lo, hi) in enumerate(
                self._dec):
            raw = (word >> start) & mask
            if signed and raw & sign_bit:
                raw -= span
            v = raw * scale + offset
            if not lo <= v <= hi:
                return i
            out.append(float(v))
        return tuple(out)
