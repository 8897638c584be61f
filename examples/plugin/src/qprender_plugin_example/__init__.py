"""A qprender plugin: one strategy and one scenario, each a class plus its schema.

- ``weighted_force_space``: ForceSpace in a weighted metric, the renderable torque
  closest to the desired one with per-joint weights w,
  γ* = argmin ½ (γ − γ_d)ᵀ W (γ − γ_d)  s.t.  J_pᵀ γ = 0,  τ_a = J_aᵀ γ*,
  closed form γ* = γ_d − W⁻¹ J_p (J_pᵀ W⁻¹ J_p)⁻¹ J_pᵀ γ_d. With W = I it is ForceSpace.
- ``hold_pose``: the device holds a fixed pose while the simulated user pulls toward
  another one with an active stiffness.

The package's ``pyproject.toml`` declares the two schemas in the ``qprender.strategies``
and ``qprender.scenarios`` entry-point groups; that is all qprender needs.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from pydantic import Field

from qprender import RenderState, Strategy
from qprender.app.config import BuildContext, PerJoint, Positive, ScenarioSchema, StrategySchema
from qprender.problem import AffineMap, ClosedForm, Equality, Objective, StrategyTerms
from qprender.scenarios import Scenario

FloatArray = np.ndarray


class WeightedForceSpace(Strategy):
    """ForceSpace with the torque error weighted per joint (see the module docstring).

    Args:
        stiffness: k of K_i = k·I [N·m/rad] (or a per-joint diagonal).
        weights: w per joint, > 0 (one value applies to every joint).
    """

    name = "weighted_force_space"

    def __init__(self, stiffness: ArrayLike, weights: ArrayLike) -> None:
        super().__init__(stiffness)
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if w.size == 0 or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise ValueError(f"weights must be finite and > 0, got {weights!r}")
        self.weights = w

    def terms(self, state: RenderState, x_d: FloatArray) -> StrategyTerms:
        n, m = state.n, state.m
        w = np.resize(self.weights, n)
        gamma_d = self.desired_torque(state, x_d)

        def closed_form() -> ClosedForm:
            B = state.J_p
            if B.shape[1] == 0:
                return ClosedForm(gamma_d.copy(), state.degenerate)
            scaled = B / w[:, None]  # W⁻¹ J_p
            lam, _, rank, _ = np.linalg.lstsq(B.T @ scaled, B.T @ gamma_d, rcond=1e-10)
            return ClosedForm(gamma_d - scaled @ lam, bool(rank < B.shape[1]) or state.degenerate)

        return StrategyTerms(
            objective=Objective(np.diag(w), -w * gamma_d),
            equality=Equality(state.J_p.T.copy(), np.zeros(n - m)),
            actuator_map=AffineMap(state.J_a.T.copy(), np.zeros(m)),
            pose_map=None,
            closed_form=closed_form,
            gamma_d=gamma_d,
        )

    def proxy_torque(self, state: RenderState, z: FloatArray) -> FloatArray:
        """γ* = z."""
        return np.array(z, dtype=np.float64)


class WeightedForceSpaceConfig(StrategySchema):
    """``strategy: {name: weighted_force_space, stiffness: 0.5, weights: [1.0, 4.0]}``"""

    name: Literal["weighted_force_space"]  # stiffness (K_i) comes with StrategySchema
    weights: list[Positive] = Field(min_length=1)

    def build(self, ctx: BuildContext) -> WeightedForceSpace:
        return WeightedForceSpace(self.stiffness, np.resize(self.weights, ctx.n))


class HoldPose(Scenario):
    """x_d is a fixed pose; the simulated user pulls toward ``user_pose`` with
    γ_u = K_active (user_pose − x).

    Args:
        pose: the held pose [rad]. user_pose: where the user pulls [rad].
        active_stiffness: the user's active stiffness [N·m/rad]. duration: [s].
    """

    name = "hold_pose"

    def __init__(self, pose: ArrayLike, user_pose: ArrayLike, active_stiffness: float = 0.1,
                 duration: float = 2.0) -> None:
        self.pose = np.asarray(pose, dtype=np.float64)
        self.user_pose = np.asarray(user_pose, dtype=np.float64)
        self.active_stiffness, self.duration = active_stiffness, duration

    def target(self, t: float, x: FloatArray) -> FloatArray:
        return self.pose.copy()

    def user_torque(self, t: float, x: FloatArray) -> FloatArray:
        return self.active_stiffness * (self.user_pose - x)


class HoldPoseConfig(ScenarioSchema):
    """``scenario: {name: hold_pose, pose_deg: [25, 30], user_pose_deg: [15, 20]}``"""

    name: Literal["hold_pose"]
    pose_deg: PerJoint
    user_pose_deg: PerJoint
    active_stiffness: Positive = 0.1
    duration: Positive = 2.0

    def build(self, ctx: BuildContext) -> HoldPose:
        return HoldPose(ctx.radians(self.pose_deg, "pose_deg"),
                        ctx.radians(self.user_pose_deg, "user_pose_deg"),
                        self.active_stiffness, self.duration)

    def poses_deg(self, n: int) -> list[tuple[str, np.ndarray]]:
        return [("pose_deg", np.resize(np.asarray(self.pose_deg, dtype=float), n))]
