"""The built-in strategies and exact constraints rendered over a batch of states.

Every built-in strategy's QP (docs/theory.md) is written for B states at once, as stacked
arrays: the objective ½zᵀPz + qᵀz, the underactuation rows A z = b and the actuator map
τ_a = M z + c. One solve serves them all: the equality-only optimum z₀ and the family
z(τ) = z₀ + W (τ − τ₀) of the best z for each command (the KKT systems of
[`qprender.projection`][qprender.projection], batched with ``numpy.linalg.solve``). The
constraints a batch takes are boxes on each actuator (`ActuatorSaturation`, and
`EnergyTank` without a motion trend), so the exact answer is τ₀ clipped into its box
whenever the reduced Hessian WᵀPW is diagonal (always with one actuator per finger); a
state where it is not is flagged, never answered approximately.

The per-state objects ([`Renderer`][qprender.Renderer] with the strategies' own ``terms``
and closed forms) are the oracle: tests/test_batch.py holds every batched term, command
and proxy against them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..arrays import FloatArray
from ..constraints import ActuatorSaturation, EnergyTank
from ..constraints.base import Constraint
from ..constraints.observer import FORCE_FLOOR
from ..errors import ConfigurationError
from ..passivity import PSD_RTOL
from ..projection import SEPARABLE_RTOL
from ..state import RCOND_DEGENERATE
from ..strategies import ActuatorSpace, ForceSpace, Naive, OperationalSpace, Strategy
from ..strategies.base import MAX_TARGET
from ..strategies.operational_space import MAX_USER_STIFFNESS

#: The built-in strategies a batch renders.
BATCHED_STRATEGIES = (ForceSpace, OperationalSpace, ActuatorSpace, Naive)
#: States whose J has a reciprocal condition number (1-norm) below this are flagged: the
#: per-state renderer treats them apart (DEGENERATE below `RCOND_DEGENERATE`), with a
#: margin for the estimate.
RCOND_FLAG = 100.0 * RCOND_DEGENERATE


@dataclass(frozen=True)
class BatchTerms:
    """A batch's QPs: P (B, d, d), q (B, d), A (B, p, d), b (B, p), M (B, m, d),
    c (B, m), and the desired torques γ_d (B, n)."""

    P: FloatArray
    q: FloatArray
    A: FloatArray
    b: FloatArray
    M: FloatArray
    c: FloatArray
    gamma_d: FloatArray


def transposed_solve(J: FloatArray, tau: FloatArray) -> FloatArray:
    """γ = J⁻ᵀ [τ; 0] for each state of the batch: J (B, n, n), τ (B, m) → (B, n)."""
    B, n, _ = J.shape
    rhs = np.zeros((B, n, 1))
    rhs[:, : tau.shape[1], 0] = tau
    out = np.linalg.solve(np.swapaxes(J, 1, 2), rhs)[..., 0]
    return np.asarray(out, dtype=np.float64)


def reciprocal_condition(J: FloatArray) -> FloatArray:
    """1/(‖J‖₁‖J⁻¹‖₁) of each state (0 where J is singular)."""
    with np.errstate(all="ignore"):
        cond = np.linalg.cond(J, 1)
    out: FloatArray = np.where(np.isfinite(cond) & (cond > 0), 1.0 / cond, 0.0)
    return out


def _kkt(P: FloatArray, C: FloatArray) -> FloatArray:
    """[[P, Cᵀ], [C, 0]] for each state."""
    B, d, _ = P.shape
    r = C.shape[1]
    K = np.zeros((B, d + r, d + r))
    K[:, :d, :d] = P
    K[:, :d, d:] = np.swapaxes(C, 1, 2)
    K[:, d:, :d] = C
    return K


def equality_optimum(t: BatchTerms) -> FloatArray:
    """z₀ = argmin ½zᵀPz + qᵀz s.t. A z = b, each state (B, d)."""
    d = t.P.shape[1]
    rhs = np.concatenate((-t.q, t.b), axis=1)[..., None]
    z0 = np.linalg.solve(_kkt(t.P, t.A), rhs)[:, :d, 0]
    return np.asarray(z0, dtype=np.float64)


def command_family(t: BatchTerms) -> FloatArray:
    """W = ∂z/∂τ along the optimal family (B, d, m): the KKT system with the rows A z = 0
    and M z = τ, solved for the m unit commands."""
    B, d, _ = t.P.shape
    p, m = t.A.shape[1], t.M.shape[1]
    rhs = np.zeros((B, d + p + m, m))
    rhs[:, d + p:, :] = np.eye(m)
    W = np.linalg.solve(_kkt(t.P, np.concatenate((t.A, t.M), axis=1)), rhs)[:, :d]
    return np.asarray(W, dtype=np.float64)


def matvec(A: FloatArray, v: FloatArray) -> FloatArray:
    """A v for each state: (B, r, k) × (B, k) → (B, r)."""
    out: FloatArray = np.einsum("bij,bj->bi", A, v)
    return out


class BatchStrategy:
    """One built-in strategy's terms over a batch: the trials' strategy objects (same
    class), their stiffnesses stacked.

    Raises:
        ConfigurationError: a strategy the batch cannot render, or mixed classes.
    """

    def __init__(self, strategies: Sequence[Strategy], n: int, m: int) -> None:
        kind = type(strategies[0])
        if kind not in BATCHED_STRATEGIES or any(type(s) is not kind for s in strategies):
            names = sorted({type(s).__name__ for s in strategies})
            raise ConfigurationError("strategy", f"a batch renders one of "
                                     f"{', '.join(k.__name__ for k in BATCHED_STRATEGIES)}, "
                                     f"got {', '.join(names)}")
        self.kind, self.n, self.m = kind, n, m
        self.strategies = list(strategies)
        #: K_i's diagonal of each trial (B, n)
        self.K_i = np.stack([s.stiffness_diagonal(n) for s in strategies])
        self._k_bar = np.array([float(np.mean(s.stiffness)) for s in strategies])
        self._k_q: FloatArray | None = None
        if kind is ActuatorSpace:
            fixed = [s._k_q for s in strategies]  # type: ignore[attr-defined]
            if all(k is not None for k in fixed):
                self._k_q = np.stack([np.broadcast_to(k, (m,)) for k in fixed])
            elif any(k is not None for k in fixed):
                raise ConfigurationError("actuator_stiffness", "every trial of a batch "
                                         "fixes K_q, or none does")
        self.estimators = [s.estimator for s in strategies
                           if isinstance(s, OperationalSpace)]
        self._fixed_K_st = None
        if kind is OperationalSpace and all(e is None for e in self.estimators):
            self._fixed_K_st = np.stack([s.user_stiffness(n) for s in strategies])  # type: ignore[attr-defined]

    @property
    def has_pose_variable(self) -> bool:
        return self.kind is OperationalSpace

    def user_stiffness(self) -> FloatArray:
        """K_st of each trial for this step (B, n, n): fixed, or each estimator's
        current estimate."""
        if self._fixed_K_st is not None:
            return self._fixed_K_st
        return np.stack([np.asarray(s.user_stiffness(self.n))  # type: ignore[attr-defined]
                         for s in self.strategies])

    def terms(self, x: FloatArray, J: FloatArray, x_d: FloatArray,
              K_st: FloatArray | None = None) -> BatchTerms:
        """The QPs at poses x (B, n), Jacobians J (B, n, n), targets x_d (B, n); K_st
        (B, n, n) for OperationalSpace."""
        B, n, m = x.shape[0], self.n, self.m
        J_a, J_p = J[:, :, :m], J[:, :, m:]
        gamma_d = self.K_i * (x_d - x)
        eye_n = np.broadcast_to(np.eye(n), (B, n, n))
        if self.kind is ForceSpace:
            return BatchTerms(eye_n, -gamma_d, np.swapaxes(J_p, 1, 2), np.zeros((B, n - m)),
                              np.swapaxes(J_a, 1, 2), np.zeros((B, m)), gamma_d)
        if self.kind is Naive:
            tau = np.einsum("bji,bj->bi", J_a, gamma_d)
            return BatchTerms(np.broadcast_to(np.eye(m), (B, m, m)), -tau, np.zeros((B, 0, m)),
                              np.zeros((B, 0)), np.broadcast_to(np.eye(m), (B, m, m)),
                              np.zeros((B, m)), gamma_d)
        if self.kind is ActuatorSpace:
            error = x_d - x
            if self._k_q is not None:
                k_q = self._k_q
            else:
                col = np.mean(np.linalg.norm(J_a, axis=1), axis=1)
                k_q = np.repeat((self._k_bar * col * col)[:, None], m, axis=1)
            M = np.zeros((B, m, n))
            M[:, np.arange(m), np.arange(m)] = k_q
            JT = np.swapaxes(J, 1, 2)
            return BatchTerms(JT @ J, -matvec(JT, error), np.zeros((B, 0, n)),
                              np.zeros((B, 0)), M, np.zeros((B, m)), gamma_d)
        assert K_st is not None
        A = np.swapaxes(J_p, 1, 2) @ K_st
        M = np.swapaxes(J_a, 1, 2) * self.K_i[:, None, :]
        return BatchTerms(eye_n, -x_d, A, matvec(A, x), M, -matvec(M, x), gamma_d)

    def proxy_torque(self, x: FloatArray, z: FloatArray,
                     gamma_r: FloatArray) -> FloatArray:
        """γ* of each trial: z (ForceSpace), K_i (x* − x) (OperationalSpace), else the
        rendered torque (the strategies without a proxy torque)."""
        if self.kind is ForceSpace:
            return z
        if self.kind is OperationalSpace:
            out: FloatArray = self.K_i * (z - x)
            return out
        return gamma_r


@dataclass
class BatchProxy:
    """A batch's rendering step: the commands τ_a (B, m), the rendered torques
    γ_r = J⁻ᵀ[τ_a; 0] (B, n), the desired γ_d and proxy γ* torques (B, n), the decision
    variables z (B, d), the proxy pose (B, n; NaN without one), the tank's level (B,; NaN
    without one), and ``flagged`` (B,): the states this batch did not render exactly (a
    non-finite or out-of-range input, a degenerate J, a coupled reduced problem); their
    numbers are not to be used."""

    tau: FloatArray
    gamma_r: FloatArray
    gamma_d: FloatArray
    gamma_star: FloatArray
    z: FloatArray
    x_proxy: FloatArray
    energy: FloatArray
    flagged: NDArray[np.bool_]


class BatchTank:
    """`EnergyTank` (without a motion trend) over a batch: each trial's level, booked and
    bounded as the tank books and bounds it."""

    def __init__(self, tanks: Sequence[EnergyTank], m: int) -> None:
        if any(t.observer.window for t in tanks):
            raise ConfigurationError("energy_tank.window", "a batch renders the tank "
                                     "without a motion trend (window: 0)")
        self.capacity = np.array([t.capacity for t in tanks])
        self.minimum = np.array([t.minimum for t in tanks])
        self.margin = np.stack([np.broadcast_to(t.margin, (m,)) for t in tanks])
        self.energy = np.array([t.energy for t in tanks])
        self.m = m

    def observe(self, increment: FloatArray, acted: FloatArray) -> None:
        """Book each trial's last period: ΔE = τᵀΔq_a drains, a negative ΔE refills, the
        level is capped."""
        delta = np.einsum("bi,bi->b", acted, increment)
        self.energy = np.minimum(self.capacity, self.energy - delta)

    def box(self) -> tuple[FloatArray, FloatArray]:
        """|τ_i| ≤ B / (m δ_i) of each trial, B = max(E − E_min, 0) (a bound below
        `FORCE_FLOOR` is 0)."""
        budget = (np.maximum(self.energy - self.minimum, 0.0) / self.m)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            hi = budget / self.margin
            lo = budget / -self.margin
        return np.where(lo > -FORCE_FLOOR, 0.0, lo), np.where(hi < FORCE_FLOOR, 0.0, hi)


class BatchRenderer:
    """The renderer of a batch of trials: one built-in strategy, a saturation and
    optionally an energy tank (see the module docstring).

    Args:
        strategies: each trial's strategy (one class).
        constraints: each trial's constraints: an `ActuatorSaturation` first, then
            optionally an `EnergyTank` (window 0).
        n, m: joints and actuators of a trial.
        dt: the control period [s].

    Raises:
        ConfigurationError: a strategy or constraint the batch cannot render.
    """

    def __init__(self, strategies: Sequence[Strategy],
                 constraints: Sequence[Sequence[Constraint]], n: int, m: int,
                 dt: float) -> None:
        self.strategy = BatchStrategy(strategies, n, m)
        self.n, self.m, self.dt = n, m, dt
        limits, tanks = [], []
        for i, cs in enumerate(constraints):
            kinds = [type(c) for c in cs]
            if not kinds or kinds[0] is not ActuatorSaturation or any(
                    k not in (ActuatorSaturation, EnergyTank) for k in kinds) or \
                    kinds.count(EnergyTank) > 1:
                raise ConfigurationError(f"constraints[{i}]", "a batch renders an "
                                         "actuator_saturation, optionally with an "
                                         f"energy_tank; got {[k.__name__ for k in kinds]}")
            limits.append(np.min([c.actuator_limit(m) for c in cs
                                  if isinstance(c, ActuatorSaturation)], axis=0))
            tanks.append(next((c for c in cs if isinstance(c, EnergyTank)), None))
        if any(t is None for t in tanks) and any(t is not None for t in tanks):
            raise ConfigurationError("constraints", "every trial of a batch has the tank, or "
                                     "none has")
        self.limit = np.stack(limits)  # (B, m)
        self.tank = BatchTank([t for t in tanks if t is not None], m) \
            if tanks[0] is not None else None
        B = len(strategies)
        self._applied = np.zeros((B, m))

    def applied(self, force: FloatArray) -> None:
        """The commands that acted over the period after the last step (the safety
        filter's output), which the tank books next."""
        self._applied = np.array(force, dtype=np.float64)

    def step(self, x: FloatArray, J: FloatArray, x_d: FloatArray, qdot_a: FloatArray,
             K_st: FloatArray | None = None) -> BatchProxy:
        """One step of every trial: poses x (B, n), Jacobians J (B, n, n), targets x_d
        (B, n), the measured actuator velocities q̇_a (B, m); K_st (B, n, n) for
        OperationalSpace (its estimators' current estimates)."""
        B, n, m = x.shape[0], self.n, self.m
        flagged = ~np.all(np.abs(x_d) < MAX_TARGET, axis=1)
        if K_st is not None:
            flagged |= ~np.all(np.abs(K_st) < MAX_USER_STIFFNESS, axis=(1, 2))
        flagged |= reciprocal_condition(J) < RCOND_FLAG
        if self.tank is not None:
            self.tank.observe(qdot_a * self.dt, self._applied)
        with np.errstate(all="ignore"):
            terms = self.strategy.terms(x, J, np.where(flagged[:, None], x, x_d), K_st)
            z0 = equality_optimum(terms)
            W = command_family(terms)
            tau0 = matvec(terms.M, z0) + terms.c
            lo, hi = -self.limit, self.limit
            if self.tank is not None:
                t_lo, t_hi = self.tank.box()
                lo, hi = np.maximum(lo, t_lo), np.minimum(hi, t_hi)
            if m > 1:
                H = np.swapaxes(W, 1, 2) @ terms.P @ W
                diagonal = np.abs(np.diagonal(H, axis1=1, axis2=2)).max(axis=1)
                off = np.abs(H - H * np.eye(m)).max(axis=(1, 2))
                flagged |= ~(off <= SEPARABLE_RTOL * np.where(diagonal > 0, diagonal, 1.0))
            tau = np.clip(tau0, lo, hi)
            z = z0 + matvec(W, tau - tau0)
            tau = matvec(terms.M, z) + terms.c  # the command of the answer, as the guard's
            tau = np.minimum(np.maximum(tau, -self.limit), self.limit)
            gamma_r = transposed_solve(J, tau)
            finite = (np.isfinite(tau).all(axis=1) & np.isfinite(gamma_r).all(axis=1)
                      & np.isfinite(z).all(axis=1))
        flagged |= ~finite
        x_proxy = z if self.strategy.has_pose_variable else np.full((B, n), np.nan)
        energy = self.tank.energy.copy() if self.tank is not None else np.full(B, np.nan)
        return BatchProxy(tau, gamma_r, terms.gamma_d,
                          self.strategy.proxy_torque(x, z, gamma_r), z, x_proxy, energy,
                          flagged)


def rendered_stiffness(strategy: BatchStrategy, x: FloatArray, J: FloatArray,
                       K_st: FloatArray | None = None) -> FloatArray:
    """R with γ_r = R (x_d − x) of each trial's equality-only closed form (B, n, n)
    [N·m/rad], column by column as [`qprender.passivity.rendered_stiffness`][] computes
    it."""
    B, n = x.shape
    R = np.empty((B, n, n))
    for j in range(n):
        x_d = x.copy()
        x_d[:, j] += 1.0
        terms = strategy.terms(x, J, x_d, K_st)
        tau = matvec(terms.M, equality_optimum(terms)) + terms.c
        R[:, :, j] = transposed_solve(J, tau)
    return R


def stiffness_analysis(R: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray,
                                                NDArray[np.bool_]]:
    """The symmetric part's smallest and largest eigenvalues, the skew part's spectral norm
    and whether the symmetric part is indefinite (active) of each R (B, n, n), as
    [`qprender.passivity.analyse`][] judges one."""
    sym = 0.5 * (R + np.swapaxes(R, 1, 2))
    skew = 0.5 * (R - np.swapaxes(R, 1, 2))
    eig = np.linalg.eigvalsh(sym)
    scale = np.linalg.norm(R, 2, axis=(1, 2))
    scale = np.where(scale == 0.0, 1.0, scale)
    skew_norm = np.linalg.norm(skew, 2, axis=(1, 2))
    active: NDArray[np.bool_] = eig[:, 0] < -PSD_RTOL * scale
    return (np.asarray(eig[:, 0], dtype=np.float64), np.asarray(eig[:, -1], dtype=np.float64),
            np.asarray(skew_norm, dtype=np.float64), active)
