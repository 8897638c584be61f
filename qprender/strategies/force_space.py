"""Rendering in force space (Sarac et al. 2018, eq. 4–7)."""

from __future__ import annotations

from ..arrays import FloatArray
from ..problem import AffineMap, ClosedForm, Equality, Objective, StrategyTerms, identity, zeros
from ..state import RenderState
from .base import Strategy, project_out


class ForceSpace(Strategy):
    """The renderable torque closest to the desired one.

    $$
    \\gamma^* = \\operatorname{arg\\,min}_\\gamma \\tfrac12 \\|\\gamma - \\gamma_d\\|^2
    \\quad \\text{s.t.}\\quad J_p^T \\gamma = 0, \\qquad \\tau_a = J_a^T \\gamma^*,
    $$

    with closed form γ* = (I − J_p (J_pᵀJ_p)⁻¹ J_pᵀ) γ_d (eq. 5). The device renders exactly
    its proxy: γ_r = γ*.

    Args:
        stiffness: k of K_i = k·I [N·m/rad] (or a per-joint diagonal).
    """

    name = "force_space"

    def proxy_torque(self, state: RenderState, z: FloatArray) -> FloatArray:
        """γ* = z."""
        gamma: FloatArray = z.copy()
        return gamma

    def terms(self, state: RenderState, x_d: FloatArray) -> StrategyTerms:
        n = state.n
        gamma_d = self.desired_torque(state, x_d)

        def closed_form() -> ClosedForm:
            z, deficient = project_out(state.J_p, gamma_d)
            return ClosedForm(z, deficient or state.degenerate)

        return StrategyTerms(
            objective=Objective(identity(n), -gamma_d),
            equality=Equality(state.J_p.T.copy(), zeros(n - state.m)),
            actuator_map=AffineMap(state.J_a.T.copy(), zeros(state.m)),
            pose_map=None,
            closed_form=closed_form,
            gamma_d=gamma_d,
        )
