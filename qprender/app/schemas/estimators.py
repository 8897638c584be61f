"""The schemas of the user-stiffness (K_st) estimators, ``strategy.user_stiffness``, chosen
by ``kind``, and their registry."""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from ...device_description import StrictModel
from ...errors import ConfigurationError
from ...registry import Registry
from ...stiffness import DifferenceQuotient, RecursiveLeastSquares, Regularizer, StiffnessLimits
from .base import (
    MAX_ANGLE_DEG,
    BuildContext,
    EstimatorSchema,
    JointStiffness,
    PositiveAngle,
    StiffnessEntry,
    default_of,
)

#: the runtime class whose defaults the schemas below take (written once, there)
_LIMITS = StiffnessLimits()


class StiffnessLimitsSchema(StrictModel):
    """Regularisation rows of an estimated K_st [N·m/rad]."""

    # the defaults are written once, in stiffness.StiffnessLimits
    margin: JointStiffness = _LIMITS.margin
    k_min: JointStiffness = _LIMITS.k_min
    k_max: JointStiffness = _LIMITS.k_max
    max_step: JointStiffness | None = _LIMITS.max_step
    blend: Annotated[float, Field(ge=0, lt=1)] = _LIMITS.blend

    def build(self, ctx: BuildContext) -> Regularizer:
        """The regularizer; a ``blend`` pulls the estimate toward the strategy's K_i."""
        target = ctx.rendering_stiffness if self.blend > 0 else None
        return Regularizer(StiffnessLimits(self.margin, self.k_min, self.k_max, self.max_step,
                                           self.blend, target))


class FixedStiffnessSchema(EstimatorSchema):
    kind: Literal["fixed"]
    matrix: list[list[float]]

    def build(self, ctx: BuildContext) -> np.ndarray:
        """The matrix itself: OperationalSpace renders with a fixed K_st as given (no
        estimator to update each step)."""
        return ctx.matrix(self.matrix, "matrix")


class SubjectStiffnessSchema(EstimatorSchema):
    """The simulated subject's true K_st (its passive stiffness plus the user's active
    stiffness): only a study's trial has one (``qprender study``)."""

    kind: Literal["subject"]

    def build(self, ctx: BuildContext) -> np.ndarray:
        if ctx.true_stiffness is None:
            raise ConfigurationError(f"{ctx.field}.kind", "'subject' is a simulated "
                                     "subject's true K_st, which only a study has; give the "
                                     "matrix instead (kind: fixed)", "subject")
        return np.asarray(ctx.true_stiffness, dtype=np.float64)


class DifferenceQuotientSchema(EstimatorSchema):
    kind: Literal["difference_quotient"]
    initial: list[list[StiffnessEntry]]
    min_dx_deg: PositiveAngle = 1.0
    limits: StiffnessLimitsSchema = StiffnessLimitsSchema()

    def build(self, ctx: BuildContext) -> DifferenceQuotient:
        return DifferenceQuotient(ctx.matrix(self.initial, "initial"),
                                  np.radians(self.min_dx_deg), self.limits.build(ctx))


class RecursiveLeastSquaresSchema(EstimatorSchema):
    kind: Literal["rls"]
    initial: list[list[StiffnessEntry]]
    forgetting: Annotated[float, Field(gt=0, le=1)] = default_of(RecursiveLeastSquares,
                                                                 "forgetting")
    min_excitation_deg2: Annotated[float, Field(gt=0, le=MAX_ANGLE_DEG ** 2)] = 1.0
    limits: StiffnessLimitsSchema = StiffnessLimitsSchema()

    def build(self, ctx: BuildContext) -> RecursiveLeastSquares:
        return RecursiveLeastSquares(ctx.matrix(self.initial, "initial"), self.forgetting,
                                     np.radians(1.0) ** 2 * self.min_excitation_deg2,
                                     regularizer=self.limits.build(ctx))



ESTIMATORS = Registry("stiffness estimator", "qprender.estimators", {
    "fixed": f"{__name__}:FixedStiffnessSchema",
    "difference_quotient": f"{__name__}:DifferenceQuotientSchema",
    "rls": f"{__name__}:RecursiveLeastSquaresSchema",
    "subject": f"{__name__}:SubjectStiffnessSchema",
}, field="strategy.user_stiffness.kind")
