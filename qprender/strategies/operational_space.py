"""Rendering in operational space (Sarac et al. 2018, eq. 8–12)."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..errors import ConfigurationError, NonFiniteInput
from ..problem import AffineMap, ClosedForm, Equality, Objective, StrategyTerms, identity, zeros
from ..state import RenderState
from .base import Strategy, project_out

#: Estimates beyond this magnitude [N·m/rad] are not stiffnesses; treated like NaN.
MAX_USER_STIFFNESS = 1e12


@runtime_checkable
class StiffnessEstimator(Protocol):
    """Anything that reports the current estimate of the user's finger stiffness K_st."""

    def current(self) -> ArrayLike:
        """K_st = ∂γ/∂x, shape (n, n) [N·m/rad]."""
        ...


class OperationalSpace(Strategy):
    """The reachable pose closest to the desired one, under an estimated user stiffness.

    $$
    x^* = \\operatorname{arg\\,min}_x \\tfrac12 \\|x - x_d\\|^2 \\quad\\text{s.t.}\\quad
    J_p^T K_{st} (x - x_{now}) = 0, \\qquad \\tau_a = J_a^T K_i (x^* - x_{now}),
    $$

    with closed form x* = x_d − K (KᵀK)⁻¹ Kᵀ (x_d − x), K = K_stᵀ J_p (eq. 10).

    The rendered stiffness of this strategy is in general not symmetric (see
    [`qprender.passivity`][qprender.passivity]): it can inject energy.

    Args:
        stiffness: k of K_i = k·I [N·m/rad] (or a per-joint diagonal).
        user_stiffness: K_st as a fixed (n, n) matrix [N·m/rad], or an object with
            ``current()`` returning one each step (see `StiffnessEstimator`).
    """

    name = "operational_space"
    has_pose_variable = True

    def __init__(
        self, stiffness: ArrayLike, user_stiffness: ArrayLike | StiffnessEstimator
    ) -> None:
        super().__init__(stiffness)
        if isinstance(user_stiffness, StiffnessEstimator):
            self._estimator: StiffnessEstimator | None = user_stiffness
            self._fixed: FloatArray | None = None
        else:
            K = np.asarray(user_stiffness, dtype=np.float64)
            if K.ndim != 2 or K.shape[0] != K.shape[1]:
                raise ConfigurationError(
                    "user_stiffness", f"must be a square matrix, got shape {K.shape}",
                    user_stiffness)
            if not np.all(np.isfinite(K)):
                raise ConfigurationError("user_stiffness", "must be finite", user_stiffness)
            self._estimator = None
            self._fixed = K

    @property
    def estimator(self) -> StiffnessEstimator | None:
        """The online K_st estimator (``None`` when K_st is a fixed matrix); the control
        loop feeds it the sensed device torque each step."""
        return self._estimator

    def proxy_torque(self, state: RenderState, z: FloatArray) -> FloatArray:
        """γ* = K_i (x* − x)."""
        gamma: FloatArray = self.stiffness_diagonal(state.n) * (z - state.x)
        return gamma

    def user_stiffness(self, n: int) -> FloatArray:
        """K_st for this step; NaN/inf from an estimator raise `NonFiniteInput`."""
        if self._fixed is not None:
            K = self._fixed
        else:
            assert self._estimator is not None
            K = np.asarray(self._estimator.current(), dtype=np.float64)
        if K.shape != (n, n):
            raise ConfigurationError(
                "user_stiffness", f"must have shape ({n}, {n}) for this device, got {K.shape}")
        if not np.all(np.abs(K) < MAX_USER_STIFFNESS):  # also False for NaN
            raise NonFiniteInput(
                f"user stiffness K_st holds NaN, inf or |K_st| ≥ {MAX_USER_STIFFNESS:g}")
        return K

    def terms(self, state: RenderState, x_d: FloatArray) -> StrategyTerms:
        n, x = state.n, state.x
        K_st = self.user_stiffness(n)
        A = state.J_p.T @ K_st  # Kᵀ with K = K_stᵀ J_p
        M = state.J_a.T * self.stiffness_diagonal(n)  # J_aᵀ K_i
        pose_error = x_d - x

        def closed_form() -> ClosedForm:
            step, deficient = project_out(A.T, pose_error)
            return ClosedForm(x + step, deficient or state.degenerate)

        return StrategyTerms(
            objective=Objective(identity(n), -x_d),
            equality=Equality(A, A @ x),
            actuator_map=AffineMap(M, -(M @ x)),
            pose_map=AffineMap(identity(n), zeros(n)),
            closed_form=closed_form,
            gamma_d=self.desired_torque(state, x_d),
        )
