"""The finger drawn for Foxglove's 3D panel: its frames and its scene agree with its
kinematics' chain."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr
from qprender.app import scene
from qprender.kinematics import FingerChain

from .helpers import FINGER_FILE

ANGLE = st.floats(-math.pi, math.pi, allow_nan=False)


def _decoded(message: object) -> object:
    """A foxglove-sdk message as protobuf decodes it with the schema the SDK writes."""
    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory

    s = message.get_schema()  # type: ignore[attr-defined]
    decode = DecoderFactory().decoder_for(
        "protobuf", Schema(id=1, name=s.name, encoding=s.encoding, data=s.data))
    assert decode is not None
    return decode(message.encode())  # type: ignore[attr-defined]


def _rotation_y(q: object) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w  # type: ignore[attr-defined]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_the_straight_finger_points_along_x_and_flexion_bends_it_down() -> None:
    chain = qr.load_device(FINGER_FILE).kinematics.chains()[0]
    L1, L2 = chain.lengths
    np.testing.assert_allclose(scene.joint_points(chain, np.zeros(2))[-1], [L1 + L2, 0, 0])
    bent = scene.joint_points(chain, np.array([math.pi / 2, 0.0]))
    np.testing.assert_allclose(bent[-1], [0, 0, -(L1 + L2)], atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(st.lists(ANGLE, min_size=3, max_size=3))
def test_the_frame_tree_puts_every_link_where_the_kinematics_has_it(
        angles: list[float]) -> None:
    """Composing /tf's transforms from the world to each joint frame carries each link the
    scene draws in that frame (a line from the joint, along x) to the joint and the next
    one of `joint_points()` (1e-12 m); the tip frame is the chain's end."""
    chain = FingerChain("f", (2, 0, 1), ("A", "B", "C"), (0.04, 0.03, 0.02), offset=0.05)
    x = np.array(angles)
    tf: Any = _decoded(scene.frame_transforms([chain], {"proxy": x}, 123))
    pose = {"world": (np.eye(3), np.zeros(3))}
    pending = list(tf.transforms)
    while pending:  # parents first, in whatever order the message lists them
        t = next(t for t in pending if t.parent_frame_id in pose)
        pending.remove(t)
        R0, p0 = pose[t.parent_frame_id]
        v = t.translation
        pose[t.child_frame_id] = (R0 @ _rotation_y(t.rotation),
                                  p0 + R0 @ np.array([v.x, v.y, v.z]))
    points = scene.joint_points(chain, x)
    np.testing.assert_allclose(pose["proxy/f/tip"][1], points[-1], atol=1e-12)
    update: Any = _decoded(scene.scene([chain], ["proxy"], 123))
    assert [e.id for e in update.entities] == ["proxy/f/A", "proxy/f/B", "proxy/f/C"]
    for k, entity in enumerate(update.entities):
        assert entity.frame_locked and entity.frame_id == entity.id
        R, p = pose[entity.frame_id]
        ends = [p + R @ np.array([q.x, q.y, q.z]) for q in entity.lines[0].points]
        np.testing.assert_allclose(ends, points[k:k + 2], atol=1e-12)


def test_a_hand_draws_its_fingers_side_by_side() -> None:
    chains = qr.load_device("hand").kinematics.chains()
    assert [c.name for c in chains] == [f"finger{i}" for i in range(5)]
    assert [c.joints for c in chains] == [(2 * i, 2 * i + 1) for i in range(5)]
    assert len({c.offset for c in chains}) == 5
