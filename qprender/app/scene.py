"""The finger in Foxglove's 3D panel: frame transforms of its joints and a scene of its
links, from the device's kinematics (its [`FingerChain`][qprender.kinematics.FingerChain]s).

Frames. Each finger's base ``<prefix><finger>/base`` sits in ``world`` at its offset across
the hand (y); each joint's frame ``…/<JOINT>`` (``finger/MCP``, ``finger/PIP``) turns about
its parent's y axis by the joint's angle (flexion bends the finger toward −z), the next
joint a link length along x; ``…/tip`` ends the last link. One tree per pose drawn: the
measured finger (prefix ``""``), the desired pose (``target/``), and the proxy pose x* where
the strategy has one (``proxy/``).

Scene. One entity per link of each finger and pose, locked to its joint's frame: a line
along the link and a sphere at the joint, coloured by pose (`COLORS`). It does not change
with x (the frames carry the motion), so a run sends it only once in a while, for a viewer
that connects late; the joints' transforms (`joint_transforms()`) go with every pose
sent, the others (`static_transforms()`) with the scene.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from foxglove.messages import (
    Color,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

from ..arrays import FloatArray
from ..kinematics import FingerChain

#: The frame every finger's base is placed in.
WORLD = "world"
#: Each pose drawn: its frame prefix and its colour (r, g, b, a).
POSES: dict[str, str] = {"finger": "", "target": "target/", "proxy": "proxy/"}
COLORS: dict[str, tuple[float, float, float, float]] = {
    "finger": (0.20, 0.45, 0.85, 1.0), "target": (0.55, 0.55, 0.55, 0.5),
    "proxy": (0.90, 0.45, 0.10, 0.9)}
#: The links' line width and the joints' sphere diameter [m].
LINK_WIDTH, JOINT_SIZE = 0.004, 0.008


def timestamp(ns: int) -> Timestamp:
    """A Foxglove timestamp of ``ns`` nanoseconds."""
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def joint_points(chain: FingerChain, x: FloatArray) -> FloatArray:
    """The base, each joint after the first and the tip of ``chain`` at pose ``x``, in the
    world frame [m]: shape (joints + 1, 3). The base is the first joint."""
    points = np.zeros((len(chain.joints) + 1, 3))
    points[0] = (0.0, chain.offset, 0.0)
    angle = 0.0
    for k, (j, length) in enumerate(zip(chain.joints, chain.lengths, strict=True)):
        angle += float(x[j])
        points[k + 1] = points[k] + length * np.array([math.cos(angle), 0.0, -math.sin(angle)])
    return points


def _about_y(angle: float) -> Quaternion:
    return Quaternion(x=0.0, y=math.sin(angle / 2.0), z=0.0, w=math.cos(angle / 2.0))


def static_transforms(chains: Sequence[FingerChain], poses: Sequence[str],
                      ns: int) -> list[FrameTransform]:
    """The frames that do not move with x, for each pose named: each base in `WORLD`, each
    tip at the end of its last link."""
    stamp = timestamp(ns)
    out: list[FrameTransform] = []
    for pose in poses:
        prefix = POSES[pose]
        for chain in chains:
            out.append(FrameTransform(timestamp=stamp, parent_frame_id=WORLD,
                                      child_frame_id=f"{prefix}{chain.name}/base",
                                      translation=Vector3(x=0.0, y=chain.offset, z=0.0),
                                      rotation=_about_y(0.0)))
            out.append(FrameTransform(timestamp=stamp,
                                      parent_frame_id=f"{prefix}{chain.name}/{chain.names[-1]}",
                                      child_frame_id=f"{prefix}{chain.name}/tip",
                                      translation=Vector3(x=chain.lengths[-1], y=0.0, z=0.0),
                                      rotation=_about_y(0.0)))
    return out


def joint_transforms(chains: Sequence[FingerChain], poses: Mapping[str, FloatArray],
                     ns: int) -> list[FrameTransform]:
    """Each joint's frame of every chain for each pose given (`POSES`' names): the frames
    that move with x."""
    stamp = timestamp(ns)
    out: list[FrameTransform] = []
    for pose, x in poses.items():
        prefix = POSES[pose]
        for chain in chains:
            parent, reach = f"{prefix}{chain.name}/base", 0.0
            for j, name, length in zip(chain.joints, chain.names, chain.lengths, strict=True):
                child = f"{prefix}{chain.name}/{name}"
                out.append(FrameTransform(timestamp=stamp, parent_frame_id=parent,
                                          child_frame_id=child,
                                          translation=Vector3(x=reach, y=0.0, z=0.0),
                                          rotation=_about_y(float(x[j]))))
                parent, reach = child, length
    return out


def frame_transforms(chains: Sequence[FingerChain], poses: Mapping[str, FloatArray],
                     ns: int) -> FrameTransforms:
    """Every frame of every chain for each pose given: `static_transforms()` and
    `joint_transforms()` in one message."""
    return FrameTransforms(transforms=static_transforms(chains, list(poses), ns)
                           + joint_transforms(chains, poses, ns))


def scene(chains: Sequence[FingerChain], poses: Sequence[str], ns: int) -> SceneUpdate:
    """The links of every chain for each pose named, each drawn in its joint's frame (a
    line along x for the link's length, a sphere at the joint) and locked to it: the
    drawing follows the frames, so it is sent once in a while, not with every pose."""
    stamp = timestamp(ns)
    entities: list[SceneEntity] = []
    size = Vector3(x=JOINT_SIZE, y=JOINT_SIZE, z=JOINT_SIZE)
    origin = Pose(position=Vector3(x=0.0, y=0.0, z=0.0), orientation=_about_y(0.0))
    for pose in poses:
        color = Color(**dict(zip("rgba", COLORS[pose], strict=True)))
        for chain in chains:
            for name, length in zip(chain.names, chain.lengths, strict=True):
                frame = f"{POSES[pose]}{chain.name}/{name}"
                entities.append(SceneEntity(
                    timestamp=stamp, frame_id=frame, id=frame, frame_locked=True,
                    lines=[LinePrimitive(type=LinePrimitiveLineType.LineStrip,
                                         thickness=LINK_WIDTH, color=color,
                                         points=[Point3(x=0.0, y=0.0, z=0.0),
                                                 Point3(x=length, y=0.0, z=0.0)])],
                    spheres=[SpherePrimitive(pose=origin, size=size, color=color)]))
    return SceneUpdate(entities=entities)
