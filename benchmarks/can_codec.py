"""CAN codec benchmark: one frame encoded and decoded by the compiled layouts
(``Protocol.pack`` / ``Protocol.unpack``) against cantools' own ``Message.encode`` /
``Message.decode`` on the same values, per message of the finger's database.

Run it with ``python -m qprender.benchmarks.can_codec``. Medians and p99 in µs per frame,
from ``repeats`` rounds of ``number`` calls each (one timing per round, divided by
``number``), both codecs in the same run, alternating.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from qprender.can.protocol import MESSAGES, Protocol
from qprender.resources import devices_dir


@dataclass
class CodecRow:
    message: str
    cantools_median_us: float
    cantools_p99_us: float
    compiled_median_us: float
    compiled_p99_us: float

    @property
    def ratio(self) -> float:
        """cantools' median over the compiled codec's."""
        return self.cantools_median_us / self.compiled_median_us


def _rounds(call: Callable[[], object], number: int, repeats: int) -> np.ndarray:
    out = np.empty(repeats)
    for r in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            call()
        out[r] = (time.perf_counter() - t0) / number * 1e6
    return out


def codec_rows(number: int = 200, repeats: int = 200) -> list[CodecRow]:
    """Encode + decode of one frame per message (module docstring)."""
    protocol = Protocol(devices_dir() / "index_finger" / "can.dbc", nodes=1)
    rows = []
    for name in MESSAGES:
        msg, layout = protocol.message(name), protocol.layout(name)
        values = {s.name: 0.5 * (s.minimum + s.maximum) for s in layout.signals}
        ordered = [values[n] for n in layout.names]
        frame_id = protocol.frame_id(name, 1)
        data = bytes(msg.encode(values, strict=False))

        def with_cantools(values: dict[str, float] = values, data: bytes = data,
                          msg: object = msg) -> object:
            msg.encode(values, strict=True)  # type: ignore[attr-defined]
            return msg.decode(data, decode_choices=False)  # type: ignore[attr-defined]

        def compiled(ordered: list[float] = ordered, data: bytes = data, name: str = name,
                     frame_id: int = frame_id) -> object:
            protocol.pack(name, ordered, 1)
            return protocol.unpack(frame_id, data)

        a, b = [], []
        for _ in range(2):  # alternate: both see the same machine
            a.append(_rounds(with_cantools, number, repeats // 2))
            b.append(_rounds(compiled, number, repeats // 2))
        ca, cb = np.concatenate(a), np.concatenate(b)
        rows.append(CodecRow(name, float(np.median(ca)), float(np.percentile(ca, 99)),
                             float(np.median(cb)), float(np.percentile(cb, 99))))
    return rows


def main() -> None:
    print("| message | cantools median / p99 µs | compiled median / p99 µs | ratio |")
    print("|---|---|---|---|")
    for r in codec_rows():
        print(f"| {r.message} | {r.cantools_median_us:.1f} / {r.cantools_p99_us:.1f} | "
              f"{r.compiled_median_us:.2f} / {r.compiled_p99_us:.2f} | {r.ratio:.0f}× |")


if __name__ == "__main__":
    main()
