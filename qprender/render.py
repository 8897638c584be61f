"""The renderer: assemble a strategy's QP with its constraints, solve it, guard the answer.

``Renderer.build`` is a pure function of the state, the target and what the renderer
remembers (the previous command, the energy-tank level): call it to inspect the QP.
``Renderer.step`` writes the same QP into buffers it keeps between steps (its
[`RenderPlan`][qprender.plan.RenderPlan], made once per problem shape), solves it, checks the
answer with [`qprender.guard`][qprender.guard] and, when the answer is rejected, falls back to the
closed
form projected onto the constraints (or to zero force). Numeric trouble never raises from
``step``; it shows in ``Proxy.status``. A renderer's strategy, constraints and solver are
fixed once it is made (``constraints`` is a tuple).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import guard, kernels
from .arrays import FloatArray
from .constraints.base import Constraint, RowContext
from .constraints.energy_tank import EnergyTank
from .errors import ConfigurationError, NonFiniteInput, UnsupportedProblem
from .linalg import clip
from .plan import RenderPlan
from .problem import ClosedForm, InequalityRows, RenderProblem
from .projection import reduce_to_actuators
from .solvers import CLOSED_FORM, make_backend
from .solvers.base import SolverResult
from .solvers.registry import check_settings
from .state import Proxy, RenderState, Residuals, Status
from .strategies.base import Strategy, target_vector

#: The default solver: exact on these problems and the fastest QP backend measured here.
DEFAULT_SOLVER = "daqp"


class Renderer:
    """A persistent renderer: one strategy, its constraints and a solver with a kept workspace.

    Args:
        strategy: a [`Strategy`][qprender.strategies.Strategy].
        constraints: constraints whose rows are added to every step's QP.
        solver: a name from [`available_solvers()`][qprender.available_solvers] (default
            ``"daqp"``).
        verify: also check optimality of each answer (KKT residual or distance to the closed
            form); on in tests and benchmarks, off on the hot path.
        solver_settings: settings passed to the backend, overriding qprender's.

    Raises:
        ConfigurationError: a constraint does not fit the strategy (e.g.
            [`ProxyJointLimits`][qprender.ProxyJointLimits] on a strategy without a pose variable).
        SolverNotFound: the solver name is unknown or not installed.
        ConfigurationError: ``solver.settings`` the solver rejects (see
            `check_settings()`).
    """

    def __init__(
        self,
        strategy: Strategy,
        constraints: Sequence[Constraint] = (),
        solver: str = DEFAULT_SOLVER,
        verify: bool = False,
        **solver_settings: Any,
    ) -> None:
        if not isinstance(strategy, Strategy):
            raise ConfigurationError("strategy", f"must be a Strategy, got {strategy!r}",
                                     strategy)
        constraints = list(constraints)
        for i, c in enumerate(constraints):
            if not isinstance(c, Constraint):
                raise ConfigurationError(f"constraints[{i}]", f"must be a Constraint, got {c!r}",
                                         c)
            if c.requires_pose_variable and not strategy.has_pose_variable:
                raise ConfigurationError(
                    f"constraints[{i}]",
                    f"{type(c).__name__} bounds the proxy pose, but {type(strategy).__name__} "
                    "has no pose variable (only OperationalSpace does)", c)
        self.strategy = strategy
        self.constraints: tuple[Constraint, ...] = tuple(constraints)
        self.solver = solver
        self.verify = verify
        check_settings(solver, solver_settings)  # a rejected setting fails here, not per step
        kernels.load()  # compiled here (or loaded from numba's cache), never in a step
        self._backend = make_backend(solver, **solver_settings)
        self._exact_backend = solver == CLOSED_FORM
        self._tau_prev: FloatArray | None = None
        self._tau_applied: FloatArray | None = None
        self._tank = next((c for c in constraints if isinstance(c, EnergyTank)), None)
        self._limits: dict[int, FloatArray | None] = {}
        self._plan: RenderPlan | None = None

    @property
    def tau_prev(self) -> FloatArray | None:
        """The command emitted by the last step (``None`` before the first)."""
        return None if self._tau_prev is None else self._tau_prev.copy()

    @property
    def plan(self) -> RenderPlan | None:
        """The buffers the last step's QP was written into (``None`` before the first
        step); see [`qprender.plan`][qprender.plan]."""
        return self._plan

    @property
    def tank(self) -> EnergyTank | None:
        """The energy tank among the constraints, if any (its level is ``tank.energy``)."""
        return self._tank

    def applied(self, tau_a: FloatArray) -> None:
        """Say which command actually acted over the period after the last step (the safety
        filter's output: ramped, slew-limited, clipped, or zero). The next step's energy
        bookkeeping (the tank, the passivity controller) books it instead of the renderer's
        own answer; a non-finite or mis-shaped value is ignored."""
        tau = np.asarray(tau_a, dtype=np.float64)
        if self._tau_prev is not None and tau.shape == self._tau_prev.shape \
                and guard.all_finite(tau):
            self._tau_applied = tau.copy()

    def reset(self) -> None:
        """Forget the previous command, refill tanks and drop the solver's workspace."""
        self._tau_prev = None
        self._tau_applied = None
        for c in self.constraints:
            c.reset()
        self._backend.reset()

    def _previous_command(self, m: int) -> FloatArray:
        if self._tau_prev is None or self._tau_prev.shape != (m,):
            return np.zeros(m)
        return self._tau_prev

    def _actuator_limit(self, m: int) -> FloatArray | None:
        """The tightest per-actuator |τ_a| bound of the constraints, or ``None``: read once
        per m (a renderer's constraints are fixed), read-only."""
        if m in self._limits:
            return self._limits[m]
        limits = [lim for c in self.constraints if (lim := c.actuator_limit(m)) is not None]
        tightest: FloatArray | None = np.min(limits, axis=0) if limits else None
        if tightest is not None:
            tightest.setflags(write=False)
        self._limits[m] = tightest
        return tightest

    def build(self, state: RenderState, x_d: ArrayLike) -> RenderProblem:
        """Assemble this step's QP (pure: it does not advance any state). The problem's
        arrays are its own.

        Raises:
            NonFiniteInput: ``x_d`` or the user stiffness holds NaN/inf.
        """
        return self._assemble(state, x_d, None)[0]

    def _assemble(self, state: RenderState, x_d: ArrayLike,
                  kept: RenderPlan | None) -> tuple[RenderProblem, RenderPlan]:
        """The problem of this step, written into ``kept`` when it has this step's shape
        (the arrays are then only valid until the next load), else into a new plan."""
        xd = target_vector(x_d, state.n)
        terms = self.strategy.terms(state, xd)
        m = state.m
        d = terms.objective.q.shape[0]
        if self.constraints:
            ctx = RowContext(state, terms.actuator_map, terms.pose_map,
                             self._previous_command(m))
            rows = InequalityRows.stack([c.rows(ctx) for c in self.constraints], d)
        else:
            rows = InequalityRows.empty(d)
        key = RenderPlan.key_of(state.n, m, terms.objective, terms.equality, rows)
        plan = kept if kept is not None and kept.key == key \
            else RenderPlan(key, self._actuator_limit(m))
        deficient = plan.load(terms.objective, terms.equality, rows)
        problem = RenderProblem(
            qp=plan.qp, actuator_map=terms.actuator_map, pose_map=terms.pose_map,
            gamma_d=terms.gamma_d, closed_form=terms.closed_form,
            actuator_limit=plan.actuator_limit, rank_deficient=deficient,
        )
        return problem, plan

    def step(self, state: RenderState, x_d: ArrayLike) -> Proxy:
        """Render one control step: the best command the device can actually produce.

        Never raises for numeric trouble (NaN/inf targets, degenerate Jacobians, solver
        failures); the returned command is always finite and within the actuator limits.
        """
        with np.errstate(all="ignore"):  # overflow/NaN become statuses, never warnings
            return self._step(state, x_d)

    def _step(self, state: RenderState, x_d: ArrayLike) -> Proxy:
        t0 = time.perf_counter()
        m = state.m
        acted = self._tau_applied if self._tau_applied is not None \
            and self._tau_applied.shape == (m,) else self._previous_command(m)
        self._tau_applied = None
        for c in self.constraints:
            c.observe(state, acted)
        try:
            problem, self._plan = self._assemble(state, x_d, self._plan)
        except NonFiniteInput as exc:
            return self._emit_zero(state, Status.INVALID_INPUT, str(exc), t0, t0)
        t1 = time.perf_counter()
        if not problem.qp.is_finite():
            return self._emit_zero(state, Status.INVALID_INPUT, "non-finite QP data", t0, t1)

        cache: list[ClosedForm] = []

        def closed_form() -> ClosedForm:
            if not cache:
                cache.append(problem.closed_form())
            return cache[0]

        result = self._solve(problem)
        t2 = time.perf_counter()
        verdict = None
        if result.z is not None and result.found:
            # "solved" is never trusted (the guard checks it); "failed" always is. The
            # closed-form backend's answer would be compared with the very formula that
            # made it: it is certified from the problem's data instead (KKT conditions)
            verdict = guard.check(problem, result.z, self.verify, closed_form,
                                  data_checked=True, optimal=not self._exact_backend,
                                  certify=self._exact_backend)
        if verdict is not None and verdict.ok and result.z is not None:
            deficient = (problem.rank_deficient or (bool(cache) and cache[0].rank_deficient)
                         or state.degenerate)
            status = Status.DEGENERATE if deficient else Status.OK
            return self._emit(state, problem, result.z, status, result, verdict, "", t0, t1,
                              t2)
        reason = verdict.reason if verdict is not None else "solver reported failure"
        reason = f"{result.message}: {reason}" if result.message else reason
        return self._fallback(state, problem, closed_form(), result, reason, t0, t1)

    def _solve(self, problem: RenderProblem) -> SolverResult:
        try:
            return self._backend.solve(problem)
        except UnsupportedProblem:
            raise  # a usage error (closed-form on coupled rows), not a solver's failure
        except Exception as exc:  # a solver failing on bad data, ours or third-party: a status
            self._backend.reset()
            return SolverResult(None, False, None, f"{type(exc).__name__}: {exc}")

    def _fallback(self, state: RenderState, problem: RenderProblem, closed: ClosedForm,
                  result: SolverResult, reason: str, t0: float, t1: float) -> Proxy:
        if np.all(np.isfinite(closed.z)):
            reduction = reduce_to_actuators(problem, closed)
            tau = reduction.project() if problem.qp.has_inequalities else reduction.tau0
            if tau is not None:
                z = reduction.z_of(tau)
                verdict = guard.check(problem, z, data_checked=True, optimal=False)
                if verdict.ok:
                    return self._emit(state, problem, z, Status.FALLBACK, result, verdict,
                                      reason, t0, t1)
                reason += f"; projected closed form rejected too: {verdict.reason}"
        return self._emit_zero(state, Status.ZERO_FORCE, reason, t0, t1, problem, result)

    def _emit(self, state: RenderState, problem: RenderProblem, z: FloatArray, status: Status,
              result: SolverResult, verdict: guard.GuardVerdict, message: str, t0: float,
              t1: float, t2: float | None = None) -> Proxy:
        """The proxy of a z the guard accepted (its command is the verdict's). The solve
        time ends at ``t2`` (the backend's return) when given, else now (a fallback counts
        its own work)."""
        assert verdict.ok and verdict.tau_a is not None
        tau = verdict.tau_a
        lim = problem.actuator_limit
        if lim is not None:  # remove round-off beyond the limit (NaN stays NaN)
            tau = np.minimum(np.maximum(tau, -lim), lim)
        gamma = state.rendered_torque(tau)
        if not (guard.all_finite(tau) and guard.all_finite(gamma)):
            return self._emit_zero(state, Status.ZERO_FORCE, message + "; non-finite command",
                                   t0, t1, problem, result)
        self._tau_prev = tau
        pose = problem.pose_map(z) if problem.pose_map is not None else None
        tank = self._tank
        return Proxy(
            z=z, tau_a=tau, gamma_r=gamma, gamma_d=problem.gamma_d, status=status,
            solver=self.solver, x=pose, iterations=result.iterations, build_time=t1 - t0,
            solve_time=(time.perf_counter() if t2 is None else t2) - t1,
            residuals=verdict.residuals, message=message,
            energy=None if tank is None else tank.energy,
            gamma_star=self.strategy.proxy_torque(state, z),
        )

    def _emit_zero(self, state: RenderState, status: Status, message: str, t0: float,
                   t1: float, problem: RenderProblem | None = None,
                   result: SolverResult | None = None) -> Proxy:
        n, m = state.n, state.m
        tau = np.zeros(m)
        prev = self._previous_command(m)
        for c in self.constraints:  # a rate limit is honoured on the way to zero too
            bounded = c.toward_zero(prev)
            if bounded is not None and np.isfinite(bounded).all():
                tau = bounded if not tau.any() else np.where(np.abs(bounded) > np.abs(tau),
                                                             bounded, tau)
        lim = self._actuator_limit(m)
        if lim is not None:  # the hard limit wins over the rate limit
            tau = clip(tau, -lim, lim)
        self._tau_prev = tau
        gamma_d = np.zeros(n)
        if problem is not None and np.all(np.isfinite(problem.gamma_d)):
            gamma_d = problem.gamma_d
        d = n if problem is None else problem.qp.d
        tank = self._tank
        gamma = np.zeros(n)
        if tau.any():
            rendered = state.rendered_torque(tau)
            gamma = rendered if np.isfinite(rendered).all() else gamma
        return Proxy(
            z=np.zeros(d), tau_a=tau, gamma_r=gamma, gamma_d=gamma_d, status=status,
            solver=self.solver, x=None, iterations=None if result is None else result.iterations,
            build_time=t1 - t0, solve_time=time.perf_counter() - t1,
            residuals=Residuals(np.nan, np.nan, None), message=message,
            energy=None if tank is None else tank.energy,
        )


def render(
    state: RenderState,
    x_d: ArrayLike,
    strategy: Strategy,
    constraints: Sequence[Constraint] = (),
    solver: str = DEFAULT_SOLVER,
    verify: bool = False,
    **solver_settings: Any,
) -> Proxy:
    """One-shot rendering: a fresh `Renderer` and one `Renderer.step()`."""
    return Renderer(strategy, constraints, solver, verify, **solver_settings).step(state, x_d)
