"""The compiled codec (qprender.can.codec) behind Protocol.encode and decode: byte for byte
what cantools gives (the former implementation, kept here as the oracle) on any values and
any bytes, and a database it cannot compile refused at load."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qprender.can import Protocol, ProtocolError

from .helpers import FINGER_DBC

DBC = FINGER_DBC
PROTO = Protocol(DBC, nodes=5)
NAMES = ["HOST_HEARTBEAT", "COMMAND", "STATE", "PADS", "FAULT", "DEVICE_HEARTBEAT"]

# --- the compiled codec against cantools (the former implementation, kept as the oracle) ---
def oracle_encode(name: str, values: dict[str, float]) -> tuple[bytes, list[str]]:
    """What Protocol.encode did with cantools: NaN/inf → 0, clamp, snap to the grid, then
    ``encode(strict=True)``."""
    msg = PROTO.message(name)
    safe: dict[str, float] = {}
    clamped: list[str] = []
    for sig in msg.signals:
        v = float(values.get(sig.name, 0.0))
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
        else:
            steps = round((v - sig.offset) / sig.scale)
            v = steps * sig.scale + sig.offset
            eps = 1e-6 * abs(sig.scale)
            if v > hi + eps:
                v -= sig.scale
            if v < lo - eps:
                v += sig.scale
        safe[sig.name] = v
    return bytes(msg.encode(safe, strict=True)), clamped


def oracle_decode(name: str, data: bytes) -> dict[str, float] | str:
    """What Protocol.decode did with cantools: the values, or the ProtocolError kind."""
    msg = PROTO.message(name)
    if len(data) != msg.length:
        return "wrong_length"
    decoded = msg.decode(bytes(data), decode_choices=False, allow_truncated=False,
                         allow_excess=False)
    assert isinstance(decoded, dict)
    values: dict[str, float] = {}
    for sig in msg.signals:
        v = float(decoded[sig.name])  # type: ignore[arg-type]
        tol = 0.5 * abs(sig.scale)
        if not (sig.minimum - tol <= v <= sig.maximum + tol):
            return "out_of_range"
        values[sig.name] = v
    return values


def any_value(lo: float, hi: float) -> st.SearchStrategy[float]:
    span = hi - lo
    return st.one_of(st.just(lo), st.just(hi), st.floats(lo, hi),
                     st.floats(lo - span, hi + span), st.floats(allow_nan=True),
                     st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e300]))


@settings(max_examples=600)
@given(data=st.data(), name=st.sampled_from(NAMES), node=st.integers(1, 5))
def test_the_compiled_encoder_equals_cantools_byte_for_byte(data: st.DataObject, name: str,
                                                            node: int) -> None:
    values = {sig.name: data.draw(any_value(float(sig.minimum), float(sig.maximum)),
                                  label=sig.name) for sig in PROTO.message(name).signals}
    expected, expected_clamped = oracle_encode(name, values)
    frame_id, payload, clamped = PROTO.encode(name, values, node)
    assert payload == expected
    assert clamped == expected_clamped
    layout = PROTO.layout(name)
    assert PROTO.pack(name, [values[n] for n in layout.names], node) == (frame_id, payload)


@settings(max_examples=600)
@given(name=st.sampled_from(NAMES), node=st.integers(1, 5), data=st.data())
def test_the_compiled_decoder_equals_cantools_on_any_bytes(name: str, node: int,
                                                           data: st.DataObject) -> None:
    length = PROTO.message(name).length
    size = data.draw(st.one_of(st.just(length), st.integers(0, 8)), label="size")
    payload = data.draw(st.binary(min_size=size, max_size=size), label="payload")
    frame_id = PROTO.frame_id(name, node)
    expected = oracle_decode(name, payload)
    if isinstance(expected, str):
        with pytest.raises(ProtocolError) as err:
            PROTO.decode(frame_id, payload)
        assert err.value.kind == expected
        return
    decoded = PROTO.decode(frame_id, payload)
    assert decoded.values == expected  # exactly: the same arithmetic
    assert PROTO.unpack(frame_id, payload)[2] == tuple(expected.values())


def test_a_database_the_codec_cannot_compile_is_refused_at_load(tmp_path: Path) -> None:
    text = DBC.read_text().replace("SG_ detail : 8|8@1+", "SG_ detail : 15|8@0+")
    bad = tmp_path / "big-endian.dbc"
    bad.write_text(text)
    with pytest.raises(ValueError, match=r"FAULT\.detail: only little-endian"):
        Protocol(bad)
    text = DBC.read_text().replace("[-300|300]", "[-400|400]")  # 16 bits at 0.01 N: ±327.68
    bad.write_text(text)
    with pytest.raises(ValueError, match=r"COMMAND\.force_setpoint: range"):
        Protocol(bad)
