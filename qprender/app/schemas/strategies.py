"""The schemas of the strategies, ``strategy``, chosen by ``name``, and their registry."""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from ... import strategies as strat
from ...errors import ConfigurationError
from ...kinematics.base import Kinematics
from ...kinematics.hand import Hand
from ...registry import Registry
from .base import ActuatorStiffness, BuildContext, EstimatorSchema, StrategySchema


def workspace_average(kin: Kinematics, stiffness: float, grid: int = 9) -> float:
    """A constant K_q for `ActuatorSpace`: k·‖J_a[:, 0]‖² averaged over a
    ``grid`` × ``grid`` grid of a two-joint finger's pose range (over every finger of a
    hand), the paper's "avg" variant [N/m]."""
    fingers = kin.fingers if isinstance(kin, Hand) else [kin]
    values = []
    for finger in fingers:
        if finger.n != 2 or finger.m != 1:
            raise ConfigurationError("actuator_stiffness", "a workspace average is defined "
                                     f"for two-joint, one-actuator fingers, got n={finger.n},"
                                     f" m={finger.m}")
        lo, hi = finger.x_range
        q = None
        for x1 in np.linspace(lo[0], hi[0], grid):
            for x2 in np.linspace(lo[1], hi[1], grid):
                q = finger.inverse([x1, x2], q)
                J = finger.jacobian(q, [x1, x2])
                values.append(stiffness * float(np.linalg.norm(J[:, 0])) ** 2)
    return float(np.mean(values))


class ForceSpaceSchema(StrategySchema):
    name: Literal["force_space"]

    def build(self, ctx: BuildContext) -> strat.ForceSpace:
        return strat.ForceSpace(self.stiffness)


class OperationalSpaceSchema(StrategySchema):
    name: Literal["operational_space"]
    #: one of the estimators' schemas (the registry's union, see run_config_model)
    user_stiffness: EstimatorSchema

    def build(self, ctx: BuildContext) -> strat.OperationalSpace:
        k_i = np.diag(np.resize(np.asarray(self.stiffness, dtype=np.float64), ctx.n))
        sub = dataclasses.replace(ctx.at("user_stiffness"), rendering_stiffness=k_i)
        return strat.OperationalSpace(self.stiffness, self.user_stiffness.build(sub))


class ActuatorSpaceSchema(StrategySchema):
    name: Literal["actuator_space"]
    #: K_q per actuator; none: from the current J_a each step; ``workspace_average``: one
    #: constant averaged over the device's workspace (the paper's "avg")
    actuator_stiffness: (ActuatorStiffness | list[ActuatorStiffness]
                         | Literal["workspace_average"] | None) = None

    def build(self, ctx: BuildContext) -> strat.ActuatorSpace:
        k_q = self.actuator_stiffness
        if k_q == "workspace_average":
            if not isinstance(self.stiffness, float | int):
                raise ConfigurationError(f"{ctx.field}.actuator_stiffness", "a workspace "
                                         "average needs one scalar stiffness k",
                                         self.stiffness)
            k_q = workspace_average(ctx.description.kinematics, float(self.stiffness))
        return strat.ActuatorSpace(self.stiffness, k_q)


class NaiveSchema(StrategySchema):
    name: Literal["naive"]

    def build(self, ctx: BuildContext) -> strat.Naive:
        return strat.Naive(self.stiffness)


STRATEGIES = Registry("strategy", "qprender.strategies", {
    "force_space": f"{__name__}:ForceSpaceSchema",
    "operational_space": f"{__name__}:OperationalSpaceSchema",
    "actuator_space": f"{__name__}:ActuatorSpaceSchema",
    "naive": f"{__name__}:NaiveSchema",
}, field="strategy.name")
