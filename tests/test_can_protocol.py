"""The CAN protocol: the message database is the single source of layout; encoding is
safe; bad frames are faults, not crashes; rolling counters; node ids."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qprender.can import CounterCheck, Protocol, ProtocolError, RollingCounter

from .helpers import FINGER_DBC

DBC = FINGER_DBC
PROTO = Protocol(DBC, nodes=5)
NAMES = ["HOST_HEARTBEAT", "COMMAND", "STATE", "PADS", "FAULT", "DEVICE_HEARTBEAT"]


def signal_values(draw: st.DrawFn, name: str) -> dict[str, float]:
    values = {}
    for sig in PROTO.message(name).signals:
        lo, hi = float(sig.minimum), float(sig.maximum)
        values[sig.name] = draw(st.one_of(st.just(lo), st.just(hi), st.floats(lo, hi)))
    return values


@settings(max_examples=300)
@given(data=st.data(), name=st.sampled_from(NAMES), node=st.integers(1, 5))
def test_every_message_round_trips_at_its_range_limits(data: st.DataObject, name: str,
                                                       node: int) -> None:
    values = signal_values(data.draw, name)
    frame_id, payload, clamped = PROTO.encode(name, values, node)
    assert clamped == []
    assert len(payload) == PROTO.message(name).length
    decoded = PROTO.decode(frame_id, payload)
    assert decoded.name == name
    assert decoded.node == (0 if name == "HOST_HEARTBEAT" else node)
    for sig in PROTO.message(name).signals:
        assert decoded.values[sig.name] == pytest.approx(values[sig.name],
                                                         abs=0.5 * sig.scale + 1e-12)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e9, -1e9])
def test_non_finite_and_out_of_range_set_points_are_never_encoded(bad: float) -> None:
    frame_id, payload, clamped = PROTO.encode(
        "COMMAND", {"force_setpoint": bad, "pwm_duty": bad, "mode": 1, "enable": 1,
                    "counter": 3}, node=2)
    assert set(clamped) == {"force_setpoint", "pwm_duty"}
    values = PROTO.decode(frame_id, payload).values
    limit = 0.0 if not math.isfinite(bad) else 300.0
    assert abs(values["force_setpoint"]) == pytest.approx(limit)
    assert abs(values["pwm_duty"]) <= 1.0


def test_frame_ids_follow_the_node() -> None:
    assert PROTO.frame_id("COMMAND", 1) == 0x100 and PROTO.frame_id("COMMAND", 5) == 0x104
    assert PROTO.frame_id("HOST_HEARTBEAT") == 0x080
    with pytest.raises(ValueError):
        PROTO.frame_id("STATE", 6)


def test_bad_frames_are_faults_not_crashes() -> None:
    fid, payload, _ = PROTO.encode("STATE", {"stroke": 0.01, "force": 1.0, "q_passive": -0.1,
                                             "status": 0, "counter": 1}, node=1)
    for frame_id, data, kind in [
        (0x7FF, payload, "unknown_id"),
        (fid, payload[:-1], "wrong_length"),
        (fid, payload + b"\x00", "wrong_length"),
        (fid, b"", "wrong_length"),
    ]:
        with pytest.raises(ProtocolError) as err:
            PROTO.decode(frame_id, data)
        assert err.value.kind == kind
    # COMMAND's mode is 2 bits (0..3) but only 0..2 are defined: 3 is out of range
    fid, payload, _ = PROTO.encode("COMMAND", {"mode": 2}, node=1)
    tampered = bytes([*payload[:4], payload[4] | 0b11, *payload[5:]])
    with pytest.raises(ProtocolError) as err:
        PROTO.decode(fid, tampered)
    assert err.value.kind == "out_of_range"


def test_rolling_counter_detects_gaps_and_repeats() -> None:
    c = RollingCounter(16)
    assert c.check(14) is CounterCheck.FIRST
    assert c.check(15) is CounterCheck.OK
    assert c.check(0) is CounterCheck.OK  # wraps
    assert c.check(3) is CounterCheck.LOST and c.lost == 2
    assert c.check(3) is CounterCheck.REPEATED and c.repeated == 1
    assert c.check(4) is CounterCheck.OK


def test_node_ids_are_checked() -> None:
    assert len({PROTO.frame_id(n, k) for n in NAMES[1:] for k in range(1, 6)}) == 25
    with pytest.raises(ValueError, match="nodes"):
        Protocol(DBC, nodes=0)


def _variant(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = DBC.read_text()
    assert old in text, old
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


def test_the_database_identity_is_its_version_and_its_layout(tmp_path: Path) -> None:
    """CRC-32 of VERSION and of the layout (comments aside), and the file's SHA-256: a 10×
    force scale changes the layout's CRC, a new VERSION only the version's, a comment
    neither (failed first: the database had no identity, and two databases 10× apart ran
    together unnoticed)."""
    import hashlib
    import zlib

    own = PROTO.identity
    assert own.version == "qprender finger module 1"
    assert own.version_hash == zlib.crc32(own.version.encode())
    assert own.sha256 == hashlib.sha256(DBC.read_bytes()).hexdigest()
    tenfold = Protocol(_variant(tmp_path, "tenfold.dbc",
                                'force_setpoint : 0|16@1- (0.01,0) [-300|300]',
                                'force_setpoint : 0|16@1- (0.1,0) [-3000|3000]')).identity
    renamed = Protocol(_variant(tmp_path, "v2.dbc", 'VERSION "qprender finger module 1"',
                                'VERSION "qprender finger module 2"')).identity
    commented = Protocol(_variant(tmp_path, "comment.dbc", "Finger to host, 100 Hz.",
                                  "Finger to host, every 10 ms.")).identity
    assert tenfold.version_hash == own.version_hash and tenfold.layout_hash != own.layout_hash
    assert renamed.version_hash != own.version_hash and renamed.layout_hash == own.layout_hash
    assert (commented.version_hash, commented.layout_hash) == (own.version_hash,
                                                               own.layout_hash)
    assert len({own.sha256, tenfold.sha256, renamed.sha256, commented.sha256}) == 4
    assert own.matches(own.version_hash, own.layout_hash)
    assert not own.matches(own.version_hash, tenfold.layout_hash)
    assert own.describe() == (f"'qprender finger module 1' (version {own.version_hash:08x}, "
                              f"layout {own.layout_hash:08x})")


@pytest.mark.parametrize("old,new", [
    ("BO_ 2016 HOST_IDENTITY: 8 HOST", "BO_ 2017 HOST_IDENTITY: 8 HOST"),
    ("BO_ 2032 DEVICE_IDENTITY: 8 FINGER\n SG_ version_hash : 0|32@1+ (1,0)",
     "BO_ 2032 DEVICE_IDENTITY: 8 FINGER\n SG_ version_hash : 0|32@1+ (2,0)"),
])
def test_identity_messages_of_another_layout_are_refused_at_load(tmp_path: Path, old: str,
                                                                new: str) -> None:
    """Host and firmware compare databases with these two messages, so their layout may
    not change with the version."""
    with pytest.raises(ValueError, match=r"_IDENTITY must be id 0x7[ef]0, 8 bytes"):
        Protocol(_variant(tmp_path, "bad.dbc", old, new))
