"""The stiffness a strategy really renders, and whether it is passive.

Without inequality rows every strategy is linear in the pose error: the command is
τ_a = T (x_d − x), so the finger feels γ_r = R (x_d − x) with R = J⁻ᵀ Sᵀ T. A spring
γ = R (x_d − x) stores energy ½ eᵀRe and is passive (conservative and never injecting
energy) exactly when R is symmetric positive semidefinite. A skew part (R − Rᵀ)/2 is a
circulatory field: it does net work around closed paths even when the symmetric part is
PSD; an indefinite symmetric part injects energy along some directions outright.

Analytically (docs/theory.md): ForceSpace R = P_J K_i (symmetric PSD for K_i = k·I),
ActuatorSpace R = J⁻ᵀSᵀK_qSJ⁻¹ (symmetric PSD), OperationalSpace R = J⁻ᵀSᵀJ_aᵀK_iP_K, in
general not symmetric. Here R is computed from the strategy's own closed form, column by
column, so it describes exactly what the implementation renders.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from .arrays import FloatArray
from .state import RenderState
from .strategies.base import Strategy

#: Relative tolerance of the verdict: eigenvalues ≥ −PSD_RTOL·‖R‖ count as ≥ 0, and a skew
#: part below SKEW_RTOL·‖R‖ counts as 0.
PSD_RTOL = 1e-9
SKEW_RTOL = 1e-9


class PassivityVerdict(str, enum.Enum):
    """``passive``: R symmetric PSD. ``non_conservative``: symmetric part PSD but a skew
    part that does work around closed paths. ``active``: the symmetric part has a negative
    eigenvalue, so some motions receive energy from the device."""

    PASSIVE = "passive"
    NON_CONSERVATIVE = "non_conservative"
    ACTIVE = "active"


@dataclass(frozen=True)
class StiffnessAnalysis:
    """The rendered stiffness at one state.

    Attributes:
        R: rendered stiffness, γ_r = R (x_d − x), shape (n, n) [N·m/rad].
        symmetric_eigenvalues: eigenvalues of (R + Rᵀ)/2, ascending [N·m/rad].
        skew_norm: spectral norm of (R − Rᵀ)/2 [N·m/rad].
        verdict: see `PassivityVerdict`.
    """

    R: FloatArray
    symmetric_eigenvalues: FloatArray
    skew_norm: float
    verdict: PassivityVerdict


def rendered_stiffness(strategy: Strategy, state: RenderState) -> FloatArray:
    """R with γ_r = R (x_d − x) for the strategy's equality-only closed form [N·m/rad]."""
    n = state.n
    R = np.zeros((n, n))
    for j in range(n):
        x_d = state.x.copy()
        x_d[j] += 1.0
        terms = strategy.terms(state, x_d)
        tau = terms.actuator_map(terms.closed_form().z)
        R[:, j] = state.rendered_torque(tau)
    return R


def analyse(R: FloatArray) -> StiffnessAnalysis:
    """Symmetric-part eigenvalues, skew norm and verdict of a stiffness matrix."""
    sym = 0.5 * (R + R.T)
    skew = 0.5 * (R - R.T)
    eig = np.linalg.eigvalsh(sym)
    scale = float(np.linalg.norm(R, 2)) or 1.0
    skew_norm = float(np.linalg.norm(skew, 2))
    if eig[0] < -PSD_RTOL * scale:
        verdict = PassivityVerdict.ACTIVE
    elif skew_norm > SKEW_RTOL * scale:
        verdict = PassivityVerdict.NON_CONSERVATIVE
    else:
        verdict = PassivityVerdict.PASSIVE
    return StiffnessAnalysis(R, eig, skew_norm, verdict)


def passivity(strategy: Strategy, state: RenderState) -> StiffnessAnalysis:
    """`analyse()` of `rendered_stiffness()`: is this strategy passive here?"""
    return analyse(rendered_stiffness(strategy, state))
