"""Rendering in actuator space (Lobo et al. 2017; eq. 13 of Sarac et al. 2018)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ConfigurationError
from ..kinematics.base import Kinematics
from ..kinematics.hand import Hand
from ..linalg import lstsq
from ..problem import AffineMap, ClosedForm, Equality, Objective, StrategyTerms, zeros
from ..state import FloatArray, RenderState
from ..validation import broadcast, positive_parameter
from .base import LSTSQ_RCOND, Strategy


def workspace_average(kin: Kinematics, stiffness: float, grid: int = 9) -> float:
    """A constant K_q for :class:`ActuatorSpace`: k·‖J_a[:, 0]‖² averaged over a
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


class ActuatorSpace(Strategy):
    """The input-joint displacement that best explains the pose error, rendered as a spring.

    .. math::

        \\Delta q = \\arg\\min_{\\Delta q} \\tfrac12 \\|J \\Delta q - (x_d - x)\\|^2,
        \\qquad \\tau_a = K_q S \\Delta q,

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
