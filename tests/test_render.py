"""The renderer (qprender/render.py): what it refuses at construction, that ``build`` is
pure, that ``render`` is one fresh ``Renderer.step``, and how ``step`` treats a backend
that raises, fails or claims a wrong answer (never trusted: the guard decides, and the
fallback is the closed form projected onto the constraints); and degenerate or bad inputs
(a zero or collinear passive column, a singular J, a non-finite target or K_st, fuzzed
data) give a documented status and a finite, bounded command, never an exception."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr
from qprender import guard
from qprender.solvers.base import SolverResult
from qprender.solvers.clarabel_native import ClarabelBackend

from .generators import STRATEGIES, make_case, strategy_for

LIMIT = 0.05


def _saturating() -> tuple[qr.RenderState, np.ndarray, qr.Strategy]:
    case = make_case(3, 4, 1)
    return case.state, np.asarray(case.x_d), qr.ForceSpace(case.k)


def test_construction_refuses_what_does_not_fit() -> None:
    with pytest.raises(qr.ConfigurationError, match="strategy: must be a Strategy"):
        qr.Renderer("force_space")  # type: ignore[arg-type]
    with pytest.raises(qr.ConfigurationError, match=r"constraints\[0\]: must be a Constraint"):
        qr.Renderer(qr.ForceSpace(0.5), [0.1])  # type: ignore[list-item]
    with pytest.raises(qr.ConfigurationError, match="only OperationalSpace does"):
        qr.Renderer(qr.ForceSpace(0.5), [qr.ProxyJointLimits([0.0], [1.0])])
    with pytest.raises(qr.SolverNotFound, match="warp"):
        qr.Renderer(qr.ForceSpace(0.5), solver="warp")
    with pytest.raises(qr.ConfigurationError, match="no_such_setting"):
        qr.Renderer(qr.ForceSpace(0.5), solver="osqp", no_such_setting=1)


def test_build_is_pure_and_step_solves_what_it_builds() -> None:
    state, x_d, strategy = _saturating()
    renderer = qr.Renderer(strategy, [qr.ActuatorSaturation(LIMIT)], solver="daqp")
    first, second = renderer.build(state, x_d), renderer.build(state, x_d)
    for a, b in zip((first.qp.P, first.qp.q, first.qp.G, first.qp.upper),
                    (second.qp.P, second.qp.q, second.qp.G, second.qp.upper), strict=True):
        np.testing.assert_array_equal(a, b)
    assert renderer.tau_prev is None  # building advanced nothing
    proxy = renderer.step(state, x_d)
    assert proxy.status is qr.Status.OK
    np.testing.assert_allclose(np.abs(proxy.tau_a), LIMIT, rtol=1e-9)  # it saturates
    np.testing.assert_allclose(first.actuator_map(proxy.z), proxy.tau_a, rtol=1e-9,
                               atol=1e-12)
    np.testing.assert_array_equal(renderer.tau_prev, proxy.tau_a)


def test_render_is_one_step_of_a_fresh_renderer() -> None:
    for seed in range(5):
        case = make_case(seed, 5, 2)
        strategy = qr.ForceSpace(case.k)
        once = qr.render(case.state, case.x_d, strategy, solver="daqp")
        stepped = qr.Renderer(strategy, solver="daqp").step(case.state, case.x_d)
        np.testing.assert_array_equal(once.tau_a, stepped.tau_a)
        assert once.status is stepped.status is qr.Status.OK


class _Backend:
    """A stand-in backend returning a scripted answer (or raising)."""

    def __init__(self, answer: SolverResult | Exception) -> None:
        self.answer, self.resets = answer, 0

    def solve(self, problem: object) -> SolverResult:
        if isinstance(self.answer, Exception):
            raise self.answer
        return self.answer

    def reset(self) -> None:
        self.resets += 1


@pytest.mark.parametrize(("answer", "reason"), [
    (RuntimeError("segfault averted"), "RuntimeError: segfault averted"),
    (SolverResult(None, False, None, "max iterations"), "max iterations"),
    (SolverResult(np.full(4, 1e3), True, 7, "solved"), "solved"),  # a wrong "solved"
    (SolverResult(np.full(4, np.nan), True, 7, "solved"), "solved"),
])
def test_a_failing_or_lying_backend_falls_back_to_the_projected_closed_form(
        answer: SolverResult | Exception, reason: str) -> None:
    state, x_d, strategy = _saturating()
    exact = qr.Renderer(strategy, [qr.ActuatorSaturation(LIMIT)], solver="daqp").step(
        state, x_d)
    renderer = qr.Renderer(strategy, [qr.ActuatorSaturation(LIMIT)], solver="daqp")
    backend = _Backend(answer)
    renderer._backend = backend  # type: ignore[assignment]
    proxy = renderer.step(state, x_d)
    assert proxy.status is qr.Status.FALLBACK, proxy.message
    assert reason in proxy.message
    assert np.all(np.abs(proxy.tau_a) <= LIMIT)
    # one actuator: the projected closed form is the exact saturated optimum
    np.testing.assert_allclose(proxy.tau_a, exact.tau_a, rtol=1e-9)
    assert backend.resets == (1 if isinstance(answer, Exception) else 0)


def test_a_non_finite_target_gives_zero_force_and_keeps_no_command() -> None:
    state, x_d, strategy = _saturating()
    renderer = qr.Renderer(strategy, [qr.ActuatorSaturation(LIMIT)])
    proxy = renderer.step(state, np.full_like(x_d, np.nan))
    assert proxy.status is qr.Status.INVALID_INPUT
    np.testing.assert_array_equal(proxy.tau_a, 0.0)


def test_applied_ignores_what_cannot_have_acted_and_reset_forgets() -> None:
    state, x_d, strategy = _saturating()
    tank = qr.EnergyTank(capacity=1.0, initial=0.5, margin=1e-3)
    renderer = qr.Renderer(strategy, [qr.ActuatorSaturation(LIMIT), tank])
    renderer.step(state, x_d)
    renderer.applied(np.array([np.nan]))  # ignored: not finite
    renderer.applied(np.zeros(3))  # ignored: not one value per actuator
    assert renderer._tau_applied is None
    renderer.applied(np.array([0.01]))
    np.testing.assert_array_equal(renderer._tau_applied, [0.01])
    assert renderer.tank is tank
    renderer.reset()
    assert renderer.tau_prev is None and renderer._tau_applied is None
    assert tank.energy == pytest.approx(0.5)


SAFE = (qr.Status.OK, qr.Status.DEGENERATE, qr.Status.FALLBACK, qr.Status.ZERO_FORCE)


J_A = np.array([[60.0], [-10.0]])


J_P = np.array([[1.8], [-10.0]])


def strategies(K_st: np.ndarray) -> list[qr.Strategy]:
    return [qr.ForceSpace(1.0), qr.OperationalSpace(1.0, K_st), qr.ActuatorSpace(1.0),
            qr.Naive(1.0)]


def assert_safe(proxy: qr.Proxy, limit: float | None = None) -> None:
    assert np.all(np.isfinite(proxy.tau_a)) and np.all(np.isfinite(proxy.gamma_r))
    assert np.all(np.isfinite(proxy.z)) and np.all(np.isfinite(proxy.gamma_d))
    if limit is not None:
        assert np.all(np.abs(proxy.tau_a) <= limit * (1 + 1e-7) + 1e-9)


def test_zero_passive_column(solver: str) -> None:
    """J_p = 0: the passive joint imposes nothing; J is singular."""
    state = qr.RenderState([0.1, 0.2], J_A, np.zeros((2, 1)))
    for strategy in strategies(np.eye(2) * 0.04):
        proxy = qr.render(state, [0.4, 0.5], strategy, [qr.ActuatorSaturation(30.0)],
                          solver=solver)
        assert proxy.status in (qr.Status.DEGENERATE, qr.Status.FALLBACK), proxy.message
        assert_safe(proxy, 30.0)


def test_collinear_passive_columns(solver: str) -> None:
    J_a = np.array([[50.0], [-20.0], [10.0]])
    J_p = np.array([[1.0, 2.0], [-3.0, -6.0], [0.5, 1.0]])  # second column = 2 × first
    state = qr.RenderState([0.1, 0.2, 0.1], J_a, J_p)
    for strategy in strategies(np.eye(3) * 0.04):
        proxy = qr.render(state, [0.4, 0.5, 0.3], strategy, solver=solver)
        assert proxy.status in (qr.Status.DEGENERATE, qr.Status.FALLBACK), proxy.message
        assert_safe(proxy)


def test_tiny_user_stiffness_is_scale_invariant(solver: str) -> None:
    """K_st ≈ 0: x* depends only on the direction of K_stᵀJ_p, so 1e-30·K equals K."""
    state = qr.RenderState([0.1, 0.2], J_A, J_P)
    K = np.array([[0.04, 0.01], [0.0, 0.03]])
    ref = qr.render(state, [0.4, 0.5], qr.OperationalSpace(1.0, K), solver="closed-form")
    proxy = qr.render(state, [0.4, 0.5], qr.OperationalSpace(1.0, 1e-30 * K), solver=solver,
                      verify=True)
    assert proxy.status is qr.Status.OK, proxy.message
    np.testing.assert_allclose(proxy.tau_a, ref.tau_a, rtol=1e-6)


def test_zero_user_stiffness_is_degenerate(solver: str) -> None:
    state = qr.RenderState([0.1, 0.2], J_A, J_P)
    proxy = qr.render(state, [0.4, 0.5], qr.OperationalSpace(1.0, np.zeros((2, 2))),
                      [qr.ActuatorSaturation(30.0)], solver=solver)
    assert proxy.status in (qr.Status.DEGENERATE, qr.Status.FALLBACK), proxy.message
    assert_safe(proxy, 30.0)


@pytest.mark.parametrize("cond_power", [8, 13])
def test_nearly_singular_jacobian(solver: str, cond_power: int) -> None:
    """cond(J) = 1e8 still renders; 1e13 is flagged DEGENERATE (or falls back); always
    finite and within the saturation limit."""
    U = np.array([[np.cos(0.3), -np.sin(0.3)], [np.sin(0.3), np.cos(0.3)]])
    J = U @ np.diag([50.0, 50.0 * 10.0**-cond_power])
    state = qr.RenderState([0.1, 0.2], J[:, :1], J[:, 1:])
    for strategy in strategies(np.eye(2) * 0.04):
        proxy = qr.render(state, [0.4, 0.5], strategy, [qr.ActuatorSaturation(30.0)],
                          solver=solver)
        assert proxy.status in SAFE
        if cond_power > 10:
            assert proxy.status is not qr.Status.OK
        assert_safe(proxy, 30.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1e300])
def test_non_finite_target_gives_zero_force(solver: str, bad: float) -> None:
    state = qr.RenderState([0.1, 0.2], J_A, J_P)
    for strategy in strategies(np.eye(2) * 0.04):
        renderer = qr.Renderer(strategy, [qr.ActuatorSaturation(30.0)], solver=solver)
        proxy = renderer.step(state, [0.4, bad])
        assert proxy.status is qr.Status.INVALID_INPUT
        assert np.all(proxy.tau_a == 0.0)
        assert_safe(proxy)
        assert renderer.step(state, [0.4, 0.5]).status is qr.Status.OK  # recovers


class NaNEstimator:
    def current(self) -> np.ndarray:
        return np.array([[np.nan, 0.0], [0.0, 1.0]])


def test_non_finite_user_stiffness_from_an_estimator() -> None:
    state = qr.RenderState([0.1, 0.2], J_A, J_P)
    proxy = qr.render(state, [0.4, 0.5], qr.OperationalSpace(1.0, NaNEstimator()))
    assert proxy.status is qr.Status.INVALID_INPUT
    assert "K_st" in proxy.message
    assert_safe(proxy)


def test_clarabel_reports_solved_on_nan_data_and_the_guard_rejects_it() -> None:
    """Clarabel 0.11 says Solved with z ≈ 3e19 when the equality data hold NaN; whatever it
    says, the guard must reject the answer. Through the renderer, NaN never reaches a
    solver (INVALID_INPUT)."""
    state = qr.RenderState([0.1, 0.2], J_A, J_P)
    renderer = qr.Renderer(qr.ForceSpace(1.0), solver="clarabel")
    problem = renderer.build(state, [0.4, 0.5])
    A = problem.qp.A.copy()
    A[0, 0] = np.nan
    qp = qr.QP(problem.qp.P, problem.qp.q, A, problem.qp.b, problem.qp.G, problem.qp.lower,
               problem.qp.upper)
    poisoned = qr.RenderProblem(qp, problem.actuator_map, None, problem.gamma_d,
                                problem.closed_form)
    result = ClarabelBackend().solve(poisoned)
    if result.z is not None:
        assert not guard.check(poisoned, result.z).ok
    proxy = qr.render(state, [0.4, 0.5], qr.OperationalSpace(1.0, NaNEstimator()),
                      solver="clarabel")
    assert proxy.status is qr.Status.INVALID_INPUT


@pytest.mark.parametrize("solver", ["closed-form", "daqp", "osqp", "clarabel", "qpsolvers:osqp"])
@pytest.mark.parametrize("strategy_name", STRATEGIES)
@settings(max_examples=60)
@given(
    seed=st.integers(0, 2**32 - 1),
    slot=st.integers(0, 1),
    bad=st.sampled_from([np.nan, np.inf, -np.inf, 1e300, -1e300, 1e5, 1e-300]),
    j_scale=st.sampled_from([1e-12, 1.0, 1e6]),
)
def test_fuzzed_inputs_never_raise_and_stay_bounded(strategy_name: str, solver: str, seed: int,
                                                    slot: int, bad: float,
                                                    j_scale: float) -> None:
    case = make_case(seed, 2, 1)
    state = qr.RenderState(case.state.x, case.state.J_a * j_scale, case.state.J_p)
    x_d = np.array(case.x_d)
    x_d[slot] = bad
    limit = 25.0
    renderer = qr.Renderer(strategy_for(strategy_name, case), [qr.ActuatorSaturation(limit)],
                           solver=solver)
    for _ in range(2):
        proxy = renderer.step(state, x_d)
        assert proxy.status in (*SAFE, qr.Status.INVALID_INPUT)
        assert_safe(proxy, limit)
