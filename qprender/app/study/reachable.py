"""Where a one-actuator device can hold a relaxed finger.

A relaxed finger at rest in pose x carries the torque γ = K_f (x − x₀) of its own passive
stiffness, and the device must supply exactly that. The device renders only torques with
J_pᵀ γ = 0 (the passive joint transmits nothing), with actuator force τ_a = J_aᵀ γ within
its limit. So the poses it can hold form the curve

    J_p(x)ᵀ K_f (x − x₀) = 0,   |J_a(x)ᵀ K_f (x − x₀)| ≤ τ_max,

through the rest pose x₀: a one-parameter family, not an area. Any desired pose off the
curve is beyond the device, whatever the strategy; a slow sinusoid along it is inside.
(Damping moves the dynamic path off the curve by D ẋ; at the study's speeds this is small.)
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from ...arrays import FloatArray
from ...errors import KinematicsError
from ...kinematics.base import Kinematics
from .results import ReachableSet as ReachableSet  # the data, kept with the study's results


def reachable_set(kin: Kinematics, stiffness: FloatArray, rest: FloatArray,
                  force_limit: float, samples: int = 61) -> ReachableSet:
    """Solve J_pᵀK_f(x − x₀) = 0 for the second joint at ``samples`` first-joint angles
    across the workspace (the root nearest the previous one when several exist)."""
    if kin.n != 2 or kin.m != 1:
        raise ValueError(f"the reachable curve is defined for one finger (n=2, m=1), got "
                         f"n={kin.n}, m={kin.m}")
    lo, hi = kin.x_range
    K = np.asarray(stiffness, dtype=np.float64)
    K = K if K.ndim == 2 else np.diag(K)
    q_guess: FloatArray | None = None

    def residual(x1: float, x2: float) -> tuple[float, float]:
        nonlocal q_guess
        x = np.array([x1, x2])
        q = kin.inverse(x, q_guess)
        q_guess = q
        J = kin.jacobian(q, x)
        gamma = K @ (x - rest)
        return float(J[:, 1] @ gamma), float(J[:, 0] @ gamma)

    grid2 = np.linspace(lo[1], hi[1], 41)
    poses, forces = [], []
    previous: float | None = None
    for x1 in np.linspace(lo[0], hi[0], samples):
        try:
            values = np.array([residual(x1, x2)[0] for x2 in grid2])
        except KinematicsError:
            continue
        brackets = np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) <= 0)
        if brackets.size == 0:
            continue
        roots = [brentq(lambda x2, x1=x1: residual(x1, x2)[0], grid2[i], grid2[i + 1],
                        xtol=1e-10) for i in brackets]
        x2 = min(roots, key=lambda r: 0.0 if previous is None else abs(r - previous))
        previous = x2
        poses.append([x1, x2])
        forces.append(residual(x1, x2)[1])
    x = np.asarray(poses, dtype=np.float64).reshape(-1, 2)
    f = np.asarray(forces, dtype=np.float64)
    return ReachableSet(x, f, np.abs(f) <= force_limit)
