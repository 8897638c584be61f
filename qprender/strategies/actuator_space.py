"""Rendering in actuator space (Lobo et al. 2017; eq. 13 of Sarac et al. 2018)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..linalg import lstsq
from ..problem import AffineMap, ClosedForm, Equality, Objective, StrategyTerms, zeros
from ..state import RenderState
from ..validation import broadcast, positive_parameter
from .base import LSTSQ_RCOND, Strategy


class ActuatorSpace(Strategy):
    """The input-joint displacement that best explains the pose error, rendered as a spring.

    $$
    \\Delta q = \\operatorname{arg\\,min}_{\\Delta q} \\tfrac12 \\|J \\Delta q - (x_d - x)\\|^2,
    \\qquad \\tau_a = K_q S \\Delta q,
    $$

    with closed form Δq = J⁺ (x_d − x); S selects the actuated rows.

    Args:
        stiffness: the joint-space k [N·m/rad] (a per-joint diagonal is averaged).
        actuator_stiffness: K_q per actuator [N/m or N·m/rad]. ``None`` (default) computes
            K_q = k̄ · (mean_j ‖J_a[:, j]‖)² from the current J_a each step; a device may pass
            a constant K_q averaged over its workspace instead (the paper's "avg" read either
            way).
    """

    name = "actuator_space"

    def __init__(self, stiffness: ArrayLike, actuator_stiffness: ArrayLike | None = None) -> None:
        super().__init__(stiffness)
        self._k_q = (None if actuator_stiffness is None
                     else positive_parameter(actuator_stiffness, "actuator_stiffness"))

    def actuator_stiffness(self, state: RenderState) -> FloatArray:
        """K_q per actuator for this state [N/m or N·m/rad]."""
        if self._k_q is not None:
            return broadcast(self._k_q, state.m, "actuator_stiffness")
        k_bar = float(np.mean(self._stiffness))
        col = float(np.mean(np.linalg.norm(state.J_a, axis=0)))
        return np.full(state.m, k_bar * col * col)

    def terms(self, state: RenderState, x_d: FloatArray) -> StrategyTerms:
        n, m, J = state.n, state.m, state.J
        error = x_d - state.x
        M = np.zeros((m, n))
        M[:, :m] = np.diag(self.actuator_stiffness(state))

        def closed_form() -> ClosedForm:
            dq, rank = lstsq(J, error, LSTSQ_RCOND)
            return ClosedForm(dq, bool(rank < n))

        return StrategyTerms(
            objective=Objective(J.T @ J, -(J.T @ error)),
            equality=Equality(np.zeros((0, n)), np.zeros(0)),
            actuator_map=AffineMap(M, zeros(m)),
            pose_map=None,
            closed_form=closed_form,
            gamma_d=self.desired_torque(state, x_d),
        )
