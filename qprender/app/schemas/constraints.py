"""The schemas of the constraints, ``constraints``, each chosen by ``name``, and their
registry."""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

import numpy as np
from pydantic import Field

from ... import constraints as cons
from ...constraints.observer import rated_margin, sensor_margin
from ...errors import ConfigurationError
from ...registry import Registry
from .base import (
    Angle,
    BuildContext,
    ConstraintSchema,
    Energy,
    Force,
    NonNegativeEnergy,
    Stroke,
    default_of,
)


class ActuatorSaturationSchema(ConstraintSchema):
    name: Literal["actuator_saturation"]
    limit: Force | list[Force]

    def build(self, ctx: BuildContext) -> cons.ActuatorSaturation:
        return cons.ActuatorSaturation(self.limit)


class ActuatorRateLimitSchema(ConstraintSchema):
    name: Literal["actuator_rate_limit"]
    max_step: Force | list[Force]

    def build(self, ctx: BuildContext) -> cons.ActuatorRateLimit:
        return cons.ActuatorRateLimit(self.max_step)


class ProxyJointLimitsSchema(ConstraintSchema):
    name: Literal["proxy_joint_limits"]
    lower_deg: list[Angle]
    upper_deg: list[Angle]
    couples_actuators: ClassVar[bool] = True

    def build(self, ctx: BuildContext) -> cons.ProxyJointLimits:
        return cons.ProxyJointLimits(np.radians(self.lower_deg), np.radians(self.upper_deg))


def _rated_stroke(ctx: BuildContext) -> float:
    """The largest stroke per period at the actuator's rated speed [m]."""
    return rated_margin(ctx.description.actuator.max_speed_m_s, ctx.dt)


def _trend_noise(ctx: BuildContext, window: int) -> float:
    """3σ of a ``window``-period trend of the device's stroke sensor [m per period]."""
    stroke = ctx.description.sensors.stroke_m
    return sensor_margin(stroke.resolution, stroke.noise_std, window)


def _energy_margin(ctx: BuildContext, window: int) -> float:
    """The default δ of the tank's rows: without a trend, the rated stroke per period;
    with one, the stroke sensor's part (3σ of the trend's noise)."""
    return _rated_stroke(ctx) if window == 0 else _trend_noise(ctx, window)


class EnergyTankSchema(ConstraintSchema):
    name: Literal["energy_tank"]
    capacity: Energy
    initial: NonNegativeEnergy | None = None
    minimum: NonNegativeEnergy = default_of(cons.EnergyTank, "minimum")
    #: δ [m per period]; default: the rated stroke per period (window 0), else the sensor's
    margin: Stroke | None = None
    window: Annotated[int, Field(ge=0, le=10_000)] = default_of(cons.EnergyTank, "window")

    def build(self, ctx: BuildContext) -> cons.EnergyTank:
        margin = self.margin if self.margin is not None else _energy_margin(ctx, self.window)
        return cons.EnergyTank(self.capacity, self.initial, self.minimum, margin=margin,
                               window=self.window)


class PassivityControllerSchema(ConstraintSchema):
    name: Literal["passivity_controller"]
    #: the largest dissipating force [N]; default: the configuration's actuator_saturation
    #: limit, else the actuator's force_limit_N (never above it)
    limit: Force | None = None
    #: the largest damping [N·s/m]; default: the limit reached at 2 % of the rated speed
    damping: Force | None = None
    initial: NonNegativeEnergy = default_of(cons.PassivityController, "initial")
    #: δ, the largest stroke per period [m]; default: the rated stroke per period
    margin: Stroke | None = None
    #: δ_t [m per period]; default: 3σ of the trend's sensor noise plus the rated stroke
    #: per period over the window's lag (N/2 periods at 1 % of the rated speed)
    trend_margin: Stroke | None = None
    window: Annotated[int, Field(ge=1, le=10_000)] = default_of(cons.PassivityController,
                                                                 "window")

    def build(self, ctx: BuildContext) -> cons.PassivityController:
        act = ctx.description.actuator
        margin = self.margin if self.margin is not None else _rated_stroke(ctx)
        trend = self.trend_margin if self.trend_margin is not None else (
            _trend_noise(ctx, self.window) + 0.01 * margin * self.window / 2)
        saturation = ctx.actuator_limit if ctx.actuator_limit is not None else act.force_limit_N
        if self.limit is not None and self.limit > saturation:
            raise ConfigurationError(f"{ctx.field}.limit", f"{self.limit:g} N is above the "
                                     f"actuator's limit ({saturation:g} N): the dissipating "
                                     "force would be infeasible", self.limit)
        limit = self.limit if self.limit is not None else saturation
        damping = self.damping if self.damping is not None else (
            limit / (50.0 * act.max_speed_m_s))
        return cons.PassivityController(margin, limit, damping, trend_margin=trend,
                                        initial=self.initial, window=self.window)


CONSTRAINTS = Registry("constraint", "qprender.constraints", {
    "actuator_saturation": f"{__name__}:ActuatorSaturationSchema",
    "actuator_rate_limit": f"{__name__}:ActuatorRateLimitSchema",
    "proxy_joint_limits": f"{__name__}:ProxyJointLimitsSchema",
    "energy_tank": f"{__name__}:EnergyTankSchema",
    "passivity_controller": f"{__name__}:PassivityControllerSchema",
}, field="constraints.name")
