"""The simulated human finger: a damped spring about a rest pose, with joint stops.

    D_f ẋ = γ_u(t, x) − K_f (x − x₀) + γ_stop(x) + γ_dev

First order (quasi-static with damping): the finger's inertia is negligible at these speeds.
γ_u is the user's own torque (from the scenario; a relaxed user gives 0), γ_dev the torque
the device applies, and γ_stop a stiff spring beyond the joint range.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..errors import ConfigurationError

#: γ_u(t [s], x [rad]) → user torque [N·m]
UserTorque = Callable[[float, FloatArray], FloatArray]


def relaxed(t: float, x: FloatArray) -> FloatArray:
    """A relaxed user: no torque of their own."""
    return np.zeros_like(x)


@dataclass(frozen=True)
class UserSpring:
    """A user who steers toward a referent pose x_r(t) with an active stiffness k:
    γ_u = k (x_r(t) − x); with no referent, a relaxed user (γ_u = 0). A
    `UserTorque` like any other, and one the simulator can step in its compiled
    period (any other callable is called every substep).

    Attributes:
        stiffness: k [N·m/rad], one value or one per joint.
        referent: x_r(t [s]) [rad], or ``None`` for a relaxed user.
    """

    stiffness: float | FloatArray = 0.0
    referent: Callable[[float], FloatArray] | None = None
    _rows: dict[int, FloatArray] = field(default_factory=dict, init=False, repr=False,
                                         compare=False)

    def stiffness_row(self, n: int) -> FloatArray:
        """k for each of n joints [N·m/rad] (read-only; made once per n)."""
        cached = self._rows.get(n)
        if cached is None:
            cached = np.array(np.broadcast_to(np.asarray(self.stiffness, dtype=np.float64),
                                              (n,)))
            cached.setflags(write=False)
            self._rows[n] = cached
        return cached

    def __call__(self, t: float, x: FloatArray) -> FloatArray:
        if self.referent is None:
            return np.zeros_like(x)
        torque: FloatArray = self.stiffness * (self.referent(t) - x)
        return torque


#: The relaxed user as a spring.
RELAXED = UserSpring()


@dataclass(frozen=True)
class FingerModel:
    """Passive properties of one or more fingers (per joint, SI).

    Defaults are the healthy index finger of docs/simulator.md: passive stiffness 0.04 N·m/rad
    (0.03–0.05 measured at the MCP, the PIP of the same order), damping 0.005 N·m·s/rad
    (0.002–0.01 measured).

    Attributes:
        stiffness: K_f [N·m/rad]: per joint (n values), or a symmetric positive
            semi-definite n×n matrix when the joints are coupled (a muscle that crosses
            two joints, as the finger flexors do, stiffens both and couples them).
        damping: D_f per joint [N·m·s/rad], > 0.
        rest: rest pose x₀ [rad].
        lower, upper: joint range [rad]; beyond it the stop spring acts.
        stop_stiffness: stiffness of the joint stops [N·m/rad].
    """

    stiffness: FloatArray
    damping: FloatArray
    rest: FloatArray
    lower: FloatArray
    upper: FloatArray
    stop_stiffness: float = 5.0
    _n: int = field(init=False, repr=False, default=0)

    def __post_init__(self) -> None:
        n = len(self.rest)
        for name in ("stiffness", "damping", "rest", "lower", "upper"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            matrix = name == "stiffness" and arr.shape == (n, n)
            if (arr.shape != (n,) and not matrix) or not np.all(np.isfinite(arr)):
                shape = f"{n} finite values" + (" or an n×n matrix" if name == "stiffness"
                                                else "")
                raise ConfigurationError(f"finger.{name}", f"must be {shape}", arr)
            object.__setattr__(self, name, arr)
        if np.any(self.damping <= 0):
            raise ConfigurationError("finger.damping", "must be > 0", self.damping)
        K = self.stiffness
        if K.ndim == 1 and np.any(K < 0):
            raise ConfigurationError("finger.stiffness", "must be ≥ 0", K)
        if K.ndim == 2 and (not np.allclose(K, K.T, rtol=0.0, atol=1e-12 * np.abs(K).max())
                            or np.linalg.eigvalsh(K)[0] < -1e-12 * np.abs(K).max()):
            raise ConfigurationError("finger.stiffness", "a stiffness matrix must be "
                                     "symmetric positive semi-definite", K)
        object.__setattr__(self, "_n", n)

    @staticmethod
    def default(n: int, lower: ArrayLike, upper: ArrayLike, rest: ArrayLike | None = None,
                stiffness: float = 0.04, damping: float = 0.005) -> FingerModel:
        lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
        x0 = lo + 0.3 * (hi - lo) if rest is None else np.asarray(rest, dtype=np.float64)
        return FingerModel(np.full(n, stiffness), np.full(n, damping), x0, lo, hi)

    def passive_torque(self, x: FloatArray) -> FloatArray:
        """−K_f (x − x₀) + γ_stop(x) [N·m]."""
        stop = self.stop_stiffness * (np.maximum(self.lower - x, 0.0)
                                      - np.maximum(x - self.upper, 0.0))
        K, d = self.stiffness, x - self.rest
        torque: FloatArray = (-(K @ d) if K.ndim == 2 else -K * d) + stop
        return torque

    def stored_energy(self, x: FloatArray) -> float:
        """Elastic energy in the finger (and its stops) [J]."""
        d = x - self.rest
        over = np.maximum(self.lower - x, 0.0) + np.maximum(x - self.upper, 0.0)
        K = self.stiffness
        Kd = K @ d if K.ndim == 2 else K * d
        return float(0.5 * d @ Kd + 0.5 * self.stop_stiffness * over @ over)


#: How much stiffer than the finger's own passive stiffness a user holding a pose is (see
#: `holding()`): the pose is held to 1/51 of the distance from the finger's rest, and
#: the surrogate finger's period stays stable (it oscillated at 1000×).
HOLD_STIFFNESS_RATIO = 50.0


def holding(finger: FingerModel, pose: ArrayLike) -> UserSpring:
    """A user who holds the finger at ``pose`` [rad], as calibration asks: a spring to it,
    `HOLD_STIFFNESS_RATIO` times the finger's passive stiffness (its diagonal, for a
    coupled one), joint by joint."""
    K = finger.stiffness
    k = HOLD_STIFFNESS_RATIO * (np.diag(K) if K.ndim == 2 else K)
    target = np.array(pose, dtype=np.float64)
    target.setflags(write=False)
    return UserSpring(np.array(k, dtype=np.float64), lambda t: target)
