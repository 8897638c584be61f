"""The schemas of the scenarios, ``scenario``, chosen by ``name``, and their registry."""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from ...device_description import StrictModel
from ...registry import Registry
from ...scenarios import FreeMotion, GraspAndRelease, TrajectoryTracking, VirtualGrasp
from ...scenarios.virtual_grasp import LIMITS_DEG, SQUEEZE_DEG, START_DEG
from .base import (
    BuildContext,
    JointStiffness,
    NonNegativeSeconds,
    PerJoint,
    ScenarioSchema,
    Seconds,
    default_of,
)


class FreeMotionSchema(ScenarioSchema):
    name: Literal["free_motion"]
    center_deg: PerJoint = Field(default_factory=lambda: [20.0, 25.0])
    amplitude_deg: PerJoint = Field(default_factory=lambda: [10.0, 10.0])
    period: Seconds = default_of(FreeMotion, "period")
    active_stiffness: JointStiffness = default_of(FreeMotion, "active_stiffness")
    duration: Seconds = default_of(FreeMotion, "duration")

    def build(self, ctx: BuildContext) -> FreeMotion:
        return FreeMotion(ctx.radians(self.center_deg, "center_deg"),
                          ctx.radians(self.amplitude_deg, "amplitude_deg"), self.period,
                          self.active_stiffness, self.duration)


class GraspObject(StrictModel):
    """The virtual object and the closing user of the grasp scenarios."""

    limits_deg: PerJoint = Field(default_factory=lambda: list(LIMITS_DEG))
    start_deg: PerJoint = Field(default_factory=lambda: list(START_DEG))
    squeeze_deg: PerJoint = Field(default_factory=lambda: list(SQUEEZE_DEG))
    closing_time: Seconds = default_of(VirtualGrasp, "closing_time")
    active_stiffness: JointStiffness = default_of(VirtualGrasp, "active_stiffness")

    def poses(self, ctx: BuildContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(limits, start, squeeze) for the device's joints [rad]: each field one value, one
        per joint, or one finger's pattern."""
        return (ctx.radians(self.limits_deg, "limits_deg"),
                ctx.radians(self.start_deg, "start_deg"),
                ctx.radians(self.squeeze_deg, "squeeze_deg"))

    def poses_deg(self, n: int) -> list[tuple[str, np.ndarray]]:
        return [("limits_deg", np.resize(np.asarray(self.limits_deg, dtype=float), n)),
                ("start_deg", np.resize(np.asarray(self.start_deg, dtype=float), n))]


class GraspSettings(GraspObject):
    """The virtual object and the closing user of [`VirtualGrasp`][qprender.scenarios.VirtualGrasp]
    (shared by run and study configurations)."""

    duration: Seconds = default_of(VirtualGrasp, "duration")


    def virtual_grasp(self, ctx: BuildContext) -> VirtualGrasp:
        """The scenario these settings describe, on the device of ``ctx``."""
        return VirtualGrasp(*self.poses(ctx), self.closing_time, self.active_stiffness,
                            self.duration)


class VirtualGraspSchema(GraspSettings, ScenarioSchema):
    name: Literal["virtual_grasp"]

    def build(self, ctx: BuildContext) -> VirtualGrasp:
        return self.virtual_grasp(ctx)


class GraspCycle(GraspObject):
    """The phases of [`GraspAndRelease`][qprender.scenarios.GraspAndRelease] after the closing
    (shared
    by run and study configurations)."""

    hold_time: NonNegativeSeconds = default_of(GraspAndRelease, "hold_time")
    opening_time: Seconds = default_of(GraspAndRelease, "opening_time")
    rest_time: NonNegativeSeconds = default_of(GraspAndRelease, "rest_time")

    def grasp_and_release(self, ctx: BuildContext) -> GraspAndRelease:
        """The scenario these settings describe, on the device of ``ctx``."""
        return GraspAndRelease(*self.poses(ctx), self.closing_time, self.hold_time,
                               self.opening_time, self.rest_time, self.active_stiffness)


class GraspAndReleaseSchema(GraspCycle, ScenarioSchema):
    name: Literal["grasp_and_release"]

    def build(self, ctx: BuildContext) -> GraspAndRelease:
        return self.grasp_and_release(ctx)


class TrajectoryTrackingSchema(ScenarioSchema):
    name: Literal["trajectory_tracking"]
    center_deg: PerJoint
    amplitude_deg: PerJoint
    period: Seconds = default_of(TrajectoryTracking, "period")
    cycles: Annotated[int, Field(ge=1, le=1_000_000)] = default_of(TrajectoryTracking,
                                                                  "cycles")
    phase_deg: PerJoint | None = None

    def build(self, ctx: BuildContext) -> TrajectoryTracking:
        return TrajectoryTracking(ctx.radians(self.center_deg, "center_deg"),
                                  ctx.radians(self.amplitude_deg, "amplitude_deg"),
                                  self.period, self.cycles,
                                  None if self.phase_deg is None else
                                  ctx.radians(self.phase_deg, "phase_deg"))

    def poses_deg(self, n: int) -> list[tuple[str, np.ndarray]]:
        """The extremes center ± amplitude."""
        center = np.resize(np.asarray(self.center_deg, dtype=float), n)
        amplitude = np.abs(np.resize(np.asarray(self.amplitude_deg, dtype=float), n))
        return [("center_deg", center - amplitude), ("center_deg", center + amplitude)]


SCENARIOS = Registry("scenario", "qprender.scenarios", {
    "free_motion": f"{__name__}:FreeMotionSchema",
    "virtual_grasp": f"{__name__}:VirtualGraspSchema",
    "grasp_and_release": f"{__name__}:GraspAndReleaseSchema",
    "trajectory_tracking": f"{__name__}:TrajectoryTrackingSchema",
}, field="scenario.name")
