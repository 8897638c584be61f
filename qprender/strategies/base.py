"""The strategy interface and the helpers every strategy shares."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..errors import ConfigurationError, NonFiniteInput
from ..linalg import lstsq
from ..problem import StrategyTerms
from ..state import RenderState
from ..validation import Broadcasts, positive_parameter

#: Relative singular-value cut-off of the least-squares solves in the closed forms.
LSTSQ_RCOND = 1e-10


#: Targets beyond this magnitude [rad] are not poses; they are treated like NaN.
MAX_TARGET = 1e6


def target_vector(x_d: ArrayLike, n: int) -> FloatArray:
    """The desired pose as a length-n float vector.

    Raises:
        NonFiniteInput: x_d holds NaN, inf or a magnitude ≥ `MAX_TARGET` rad.
        ConfigurationError: x_d has the wrong length.
    """
    try:
        arr = np.asarray(x_d, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise NonFiniteInput(f"x_d is not a numeric vector: {x_d!r}") from None
    if arr.shape[0] != n:
        raise ConfigurationError("x_d", f"must have length n = {n}, got {arr.shape[0]}", x_d)
    if not all(abs(v) < MAX_TARGET for v in arr.tolist()):  # also False for NaN
        raise NonFiniteInput(f"x_d holds NaN, inf or |x_d| ≥ {MAX_TARGET:g} rad: {arr}")
    return arr


def project_out(B: FloatArray, v: FloatArray) -> tuple[FloatArray, bool]:
    """v minus its orthogonal projection onto range(B): (I − B(BᵀB)⁺Bᵀ) v.

    Returns the projected vector and whether B was rank-deficient (pseudo-inverse used).
    """
    if B.shape[1] == 0:
        return v.copy(), False
    coef, rank = lstsq(B, v, LSTSQ_RCOND)
    return v - B @ coef, bool(rank < B.shape[1])


class Strategy(ABC):
    """A rendering strategy: one QP on a decision variable z and its closed form.

    Args:
        stiffness: the rendering stiffness k of K_i = k·I [N·m/rad], > 0; a vector gives a
            per-joint diagonal K_i.
    """

    #: Name used in configs and logs.
    name: ClassVar[str]
    #: True when z is a proxy pose (then [`ProxyJointLimits`][qprender.ProxyJointLimits] applies).
    has_pose_variable: ClassVar[bool] = False

    def __init__(self, stiffness: ArrayLike) -> None:
        self._stiffness = positive_parameter(stiffness, "stiffness")
        self._diagonals = Broadcasts(self._stiffness, "stiffness")

    @property
    def stiffness(self) -> FloatArray:
        """The stiffness as given: 1 entry (scalar k) or n entries (diagonal) [N·m/rad]."""
        k: FloatArray = self._stiffness.copy()
        return k

    def stiffness_diagonal(self, n: int) -> FloatArray:
        """The diagonal of K_i for n joints [N·m/rad], built once per n (read-only)."""
        return self._diagonals(n)

    def desired_torque(self, state: RenderState, x_d: FloatArray) -> FloatArray:
        """γ_d = K_i (x_d − x) [N·m] (eq. 2)."""
        return self.stiffness_diagonal(state.n) * (x_d - state.x)

    @abstractmethod
    def terms(self, state: RenderState, x_d: FloatArray) -> StrategyTerms:
        """The objective, underactuation rows, actuator map and closed form at this state.

        ``x_d`` is a finite length-n vector (checked by the caller with
        `target_vector()`).
        """

    def proxy_torque(self, state: RenderState, z: FloatArray) -> FloatArray | None:
        """The strategy's proxy torque γ* for decision variable z [N·m], if it has one."""
        return None

    def __repr__(self) -> str:
        k = self._stiffness
        ks = f"{k[0]:g}" if k.size == 1 else np.array2string(k, precision=4)
        return f"{type(self).__name__}(stiffness={ks})"
