"""Worst-case CAN bus load of the finger protocol (``python -m qprender.can.busload``).

Worst-case bits of a classic frame with 11-bit ids, stuff bits and the 3-bit interframe
space included (Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN) schedulability
analysis", Real-Time Systems 35, 2007):

    bits(s) = 8s + 47 + ⌊(34 + 8s − 1) / 4⌋,   s = data bytes

(135 bits for 8 bytes). The bus load is Σ bits · rate / bitrate.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..resources import devices_dir
from .protocol import Protocol


def frame_bits(data_bytes: int) -> int:
    """Worst-case length of a classic 11-bit frame with ``data_bytes`` bytes [bits]."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"a classic CAN frame has 0..8 data bytes, got {data_bytes}")
    return 8 * data_bytes + 47 + (34 + 8 * data_bytes - 1) // 4


@dataclass(frozen=True)
class Traffic:
    """One message stream: name, frames per second, data bytes, worst-case bits."""

    name: str
    rate_hz: float
    data_bytes: int

    @property
    def bits_per_second(self) -> float:
        return frame_bits(self.data_bytes) * self.rate_hz


def traffic(protocol: Protocol, fingers: int, control_hz: float = 1000.0,
            pads_hz: float = 1000.0, heartbeat_hz: float = 100.0) -> list[Traffic]:
    """The protocol's streams for ``fingers`` nodes."""
    m = protocol.message
    out = [Traffic("HOST_HEARTBEAT", heartbeat_hz, m("HOST_HEARTBEAT").length)]
    for name, rate in (("COMMAND", control_hz), ("STATE", control_hz), ("PADS", pads_hz),
                       ("DEVICE_HEARTBEAT", heartbeat_hz)):
        out.append(Traffic(f"{name} ×{fingers}", rate * fingers, m(name).length))
    return out


def load(streams: list[Traffic], bitrate: float = 1e6) -> float:
    """Worst-case bus load as a fraction of ``bitrate``."""
    return sum(s.bits_per_second for s in streams) / bitrate


def main() -> None:
    """Print the worst-case bus load of the shipped protocol at 1 Mbit/s."""
    dbc = devices_dir() / "index_finger" / "can.dbc"  # a checkout's devices/, or the wheel's
    proto = Protocol(dbc, nodes=5)
    print("| case | streams | worst-case load at 1 Mbit/s |")
    print("|---|---|---|")
    cases = [
        ("one finger, everything at 1 kHz", 1, 1000.0),
        ("five fingers, everything at 1 kHz", 5, 1000.0),
        ("five fingers, pads at 100 Hz", 5, 100.0),
    ]
    for label, fingers, pads in cases:
        streams = traffic(proto, fingers, pads_hz=pads)
        parts = ", ".join(f"{s.name} {frame_bits(s.data_bytes)} b × {s.rate_hz:g}/s"
                          for s in streams)
        print(f"| {label} | {parts} | {100 * load(streams):.1f} % |")


if __name__ == "__main__":
    main()
