"""The naive baseline: ignore the underactuation."""

from __future__ import annotations

import numpy as np

from ..arrays import FloatArray
from ..problem import AffineMap, ClosedForm, Equality, Objective, StrategyTerms, identity, zeros
from ..state import RenderState
from .base import Strategy


class Naive(Strategy):
    """Send τ_a = J_aᵀ γ_d as if the passive joints could carry torque.

    Written as the trivial QP min ½‖τ − J_aᵀγ_d‖² on z = τ_a, so that actuator constraints
    (saturation, rate limit, energy tank) apply to it like to every other strategy. The
    rendered torque γ_r = J⁻ᵀ[τ_a; 0] generally differs from γ_d.

    Args:
        stiffness: k of K_i = k·I [N·m/rad] (or a per-joint diagonal).
    """

    name = "naive"

    def terms(self, state: RenderState, x_d: FloatArray) -> StrategyTerms:
        m = state.m
        gamma_d = self.desired_torque(state, x_d)
        tau = state.J_a.T @ gamma_d
        return StrategyTerms(
            objective=Objective(identity(m), -tau),
            equality=Equality(np.zeros((0, m)), np.zeros(0)),
            actuator_map=AffineMap(identity(m), zeros(m)),
            pose_map=None,
            closed_form=lambda: ClosedForm(tau.copy(), state.degenerate),
            gamma_d=gamma_d,
        )
