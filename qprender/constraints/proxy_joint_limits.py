"""Joint limits on the proxy pose (strategies with a pose variable only)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ConfigurationError
from ..problem import InequalityRows
from .base import Constraint, RowContext


class ProxyJointLimits(Constraint):
    """lower ≤ x* ≤ upper on the proxy pose of [`OperationalSpace`][qprender.OperationalSpace].

    Putting it on a strategy without a pose variable is a `ConfigurationError` when
    the renderer is built.

    Args:
        lower: lower joint limits, shape (n,) [rad]; −inf for none.
        upper: upper joint limits, shape (n,) [rad]; +inf for none.
    """

    name = "proxy_joint_limits"
    requires_pose_variable = True

    def __init__(self, lower: ArrayLike, upper: ArrayLike) -> None:
        lo = np.atleast_1d(np.asarray(lower, dtype=np.float64))
        hi = np.atleast_1d(np.asarray(upper, dtype=np.float64))
        if lo.ndim != 1 or lo.shape != hi.shape:
            raise ConfigurationError("lower", f"lower {lo.shape} and upper {hi.shape} must be "
                                     "vectors of the same length", lower)
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            raise ConfigurationError("lower", "limits must not be NaN", (lower, upper))
        if np.any(lo > hi):
            bad = np.flatnonzero(lo > hi).tolist()
            raise ConfigurationError("upper", f"must be ≥ lower (violated at joints {bad})",
                                     upper)
        self.lower, self.upper = lo, hi

    def rows(self, ctx: RowContext) -> InequalityRows:
        if ctx.pose_map is None:  # guarded at Renderer construction
            raise ConfigurationError("constraints", "ProxyJointLimits needs a pose variable")
        if self.lower.size != ctx.state.n:
            raise ConfigurationError("lower", f"has {self.lower.size} entries but the device "
                                     f"has n = {ctx.state.n} joints", self.lower)
        return InequalityRows.on_map(ctx.pose_map, self.lower, self.upper)

    def __repr__(self) -> str:
        return f"ProxyJointLimits(lower={self.lower.tolist()}, upper={self.upper.tolist()})"
