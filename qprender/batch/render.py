"""The built-in strategies and exact constraints rendered over a batch of states.

Every built-in strategy's QP (docs/theory.md) is built for each state of a batch: the
objective ½zᵀPz + qᵀz, the underactuation rows A z = b and the actuator map τ_a = M z + c.
One solve serves them all: the equality-only optimum z₀ and the family
z(τ) = z₀ + W (τ − τ₀) of the best z for each command (the KKT systems of
[`qprender.projection`][qprender.projection]), in one compiled call for the batch
([`qprender.kernels.batch`][qprender.kernels.batch]). The constraints a batch takes are
boxes on each actuator (`ActuatorSaturation`, and `EnergyTank` without a motion trend), so
the exact answer is τ₀ clipped into its box whenever the reduced Hessian WᵀPW is diagonal
(always with one actuator per finger); a state where it is not is flagged, never answered
approximately.

The per-state objects ([`Renderer`][qprender.Renderer] with the strategies' own ``terms``
and closed forms, in numpy) are the oracle: tests/test_batch.py holds every command,
rendered and proxy torque and tank level against them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..arrays import FloatArray
from ..constraints import ActuatorSaturation, EnergyTank
from ..constraints.base import Constraint
from ..errors import ConfigurationError
from ..passivity import PSD_RTOL
from ..projection import SEPARABLE_RTOL
from ..state import RCOND_DEGENERATE
from ..strategies import ActuatorSpace, ForceSpace, Naive, OperationalSpace, Strategy
from ..strategies.base import MAX_TARGET
from ..strategies.operational_space import MAX_USER_STIFFNESS

#: The built-in strategies a batch renders.
BATCHED_STRATEGIES = (ForceSpace, OperationalSpace, ActuatorSpace, Naive)
#: The solvers whose answers on these problems are the exact ones the batch computes (the
#: closed form and the active-set backends: within 1e-12 of it, docs/solvers.md). A trial
#: configured with another solver (an interior-point or ADMM backend, accurate to its
#: tolerances) is not batched: it runs on the trial engine with that solver.
EXACT_SOLVERS = ("closed-form", "daqp", "quadprog", "qpsolvers:daqp", "qpsolvers:quadprog")
#: States whose J has a reciprocal condition number (1-norm) below this are flagged: the
#: per-state renderer treats them apart (DEGENERATE below `RCOND_DEGENERATE`), with a
#: margin for the estimate.
RCOND_FLAG = 100.0 * RCOND_DEGENERATE


def transposed_solve(J: FloatArray, tau: FloatArray) -> FloatArray:
    """γ = J⁻ᵀ [τ; 0] for each state of the batch: J (B, n, n), τ (B, m) → (B, n) (NaN
    where J is singular)."""
    out = np.empty((J.shape[0], J.shape[1]))
    _kernels().transposed_rows(J, tau, tau.shape[1], out)
    return out


def _kernels() -> Any:
    from ..kernels import batch

    return batch


def check_strategy(strategy: Strategy) -> None:
    """Raise `ConfigurationError` unless a batch renders ``strategy`` (a built-in one)."""
    if type(strategy) not in BATCHED_STRATEGIES:
        raise ConfigurationError("strategy", "a batch renders "
                                 f"{', '.join(k.__name__ for k in BATCHED_STRATEGIES)}; got "
                                 f"{type(strategy).__name__}")


def check_constraints(constraints: Sequence[Constraint]) -> None:
    """Raise `ConfigurationError` unless a batch renders ``constraints``: an
    `ActuatorSaturation` first, optionally one `EnergyTank` without a motion trend."""
    kinds = [type(c) for c in constraints]
    if not kinds or kinds[0] is not ActuatorSaturation or any(
            k not in (ActuatorSaturation, EnergyTank) for k in kinds) or \
            kinds.count(EnergyTank) > 1:
        raise ConfigurationError("constraints", "a batch renders an actuator_saturation, "
                                 "optionally with an energy_tank; got "
                                 f"{[k.__name__ for k in kinds]}")
    for c in constraints:
        if isinstance(c, EnergyTank) and c.observer.window:
            raise ConfigurationError("constraints.energy_tank.window", "a batch renders "
                                     "the tank without a motion trend (window: 0)")


class BatchStrategies:
    """The trials' built-in strategies over a batch (any mix of them): each trial's code,
    its stiffnesses and, for OperationalSpace, its K_st (fixed, or its estimator's).

    Raises:
        ConfigurationError: a strategy the batch cannot render (naming it).
    """

    def __init__(self, strategies: Sequence[Strategy], n: int, m: int) -> None:
        for s in strategies:
            check_strategy(s)
        k = _kernels()
        self.n, self.m = n, m
        self.strategies = list(strategies)
        B = len(strategies)
        #: K_i's diagonal of each trial (B, n)
        self.K_i = np.stack([s.stiffness_diagonal(n) for s in strategies])
        #: the mean rendering stiffness of each trial (B,) (ActuatorSpace's K_q from J)
        self.k_bar = np.array([float(np.mean(s.stiffness)) for s in strategies])
        #: a fixed K_q of each trial (B, m) (zeros where K_q follows J)
        self.k_q = np.zeros((B, m))
        codes = []
        for b, s in enumerate(strategies):
            if isinstance(s, ForceSpace):
                codes.append(k.FORCE_SPACE)
            elif isinstance(s, OperationalSpace):
                codes.append(k.OPERATIONAL_SPACE)
            elif isinstance(s, Naive):
                codes.append(k.NAIVE)
            else:
                fixed = s._k_q  # type: ignore[attr-defined]
                codes.append(k.ACTUATOR_SPACE if fixed is None else k.ACTUATOR_SPACE_FIXED)
                if fixed is not None:
                    self.k_q[b] = np.broadcast_to(fixed, (m,))
        #: each trial's strategy code in [`qprender.kernels.batch`][qprender.kernels.batch]
        self.codes = np.array(codes, dtype=np.int64)
        self._operational = [(b, s) for b, s in enumerate(strategies)
                             if isinstance(s, OperationalSpace)]
        self._K_st = np.zeros((B, n, n))
        for b, s in self._operational:
            if s.estimator is None:
                self._K_st[b] = s.user_stiffness(n)
        self._estimated = [(b, s) for b, s in self._operational if s.estimator is not None]

    def user_stiffness(self) -> FloatArray:
        """K_st of each trial for this step (B, n, n): fixed, or its estimator's current
        estimate (NaN where the strategy refuses it: the trial is flagged); zeros for the
        strategies without one."""
        for b, s in self._estimated:
            assert s.estimator is not None
            try:  # the magnitude is checked by the kernel (the trial's flag), not here
                self._K_st[b] = s.estimator.current()
            except Exception:  # a wrong shape, an estimator that fails: the trial is flagged
                self._K_st[b] = np.nan
        return self._K_st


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


class BatchRenderer:
    """The renderer of a batch of trials: each trial's built-in strategy, its saturation and
    optionally an energy tank (see the module docstring).

    Args:
        strategies: each trial's strategy.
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
        self.strategy = BatchStrategies(strategies, n, m)
        self.n, self.m, self.dt = n, m, dt
        B = len(strategies)
        self.limit = np.empty((B, m))
        self.tank = np.zeros(B, dtype=np.int64)  #: which trials have a tank
        self.capacity, self.minimum = np.zeros(B), np.zeros(B)
        self.margin = np.ones((B, m))
        #: each trial's tank level [J] (booked by every step; 0 without a tank)
        self.energy = np.zeros(B)
        for i, cs in enumerate(constraints):
            check_constraints(cs)
            self.limit[i] = np.min([c.actuator_limit(m) for c in cs
                                    if isinstance(c, ActuatorSaturation)], axis=0)
            tank = next((c for c in cs if isinstance(c, EnergyTank)), None)
            if tank is not None:
                self.tank[i] = 1
                self.capacity[i], self.minimum[i] = tank.capacity, tank.minimum
                self.margin[i] = np.broadcast_to(tank.margin, (m,))
                self.energy[i] = tank.energy
        self._applied = np.zeros((B, m))
        _kernels()  # compiled here (or loaded from numba's cache), never in a step

    def applied(self, force: FloatArray) -> None:
        """The commands that acted over the period after the last step (the safety
        filter's output), which the tank books next."""
        self._applied = np.array(force, dtype=np.float64)

    def step(self, x: FloatArray, J: FloatArray, x_d: FloatArray, qdot_a: FloatArray,
             K_st: FloatArray | None = None) -> BatchProxy:
        """One step of every trial: poses x (B, n), Jacobians J (B, n, n), targets x_d
        (B, n), the measured actuator velocities q̇_a (B, m); K_st (B, n, n) of the
        OperationalSpace trials (`BatchStrategies.user_stiffness()`; default: the
        fixed ones). One call of
        [`render_rows()`][qprender.kernels.batch.render_rows]."""
        B, n, m = x.shape[0], self.n, self.m
        st = self.strategy
        tau, flags = np.empty((B, m)), np.empty(B, dtype=np.int64)
        gamma_r, gamma_d, gamma_star = np.empty((B, n)), np.empty((B, n)), np.empty((B, n))
        x_proxy, z, energy = np.empty((B, n)), np.empty((B, n)), np.empty(B)
        _kernels().render_rows(
            st.codes, m, J, x, x_d, st.K_i, st.k_bar, st.k_q,
            st._K_st if K_st is None else K_st, self.limit, self.tank, self.margin,
            qdot_a * self.dt, self._applied, self.energy, self.capacity, self.minimum,
            RCOND_FLAG, MAX_TARGET, MAX_USER_STIFFNESS, SEPARABLE_RTOL, m > 1, tau, gamma_r,
            gamma_d, gamma_star, x_proxy, z, energy, flags)
        return BatchProxy(tau, gamma_r, gamma_d, gamma_star, z, x_proxy, energy, flags != 0)


def rendered_stiffness(strategy: BatchStrategies, x: FloatArray, J: FloatArray,
                       K_st: FloatArray | None = None) -> FloatArray:
    """R with γ_r = R (x_d − x) of each trial's equality-only closed form (B, n, n)
    [N·m/rad], column by column as [`qprender.passivity.rendered_stiffness`][] computes
    it ([`stiffness_rows()`][qprender.kernels.batch.stiffness_rows])."""
    B, n = x.shape
    R = np.empty((B, n, n))
    _kernels().stiffness_rows(strategy.codes, strategy.m, J, x, strategy.K_i,
                              strategy.k_bar, strategy.k_q,
                              strategy._K_st if K_st is None else K_st, R)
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
