"""The output guard on the hot path (verify off, as the device loop runs it): a feasible
answer that is wrong never reaches the actuator as ``ok``, and row tolerances are bounded
absolutely as well as relatively."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr
from qprender import guard
from qprender.app.config import build_strategy
from qprender.problem import QP, AffineMap, ClosedForm, RenderProblem
from qprender.solvers.base import Backend, SolverResult

from .generators import Case, cases, hand_case, make_case

#: Every backend that qprender can run here, native and generic.


class Flipped(Backend):
    """A real backend whose answer is negated: for ForceSpace with a symmetric saturation
    it stays feasible (A z = 0 holds for −z, |τ| ≤ limit too), but its command has the wrong
    sign. Reported as solved."""

    name = "flipped"

    def __init__(self, inner: Backend) -> None:
        self.inner = inner

    def solve(self, problem: RenderProblem) -> SolverResult:
        result = self.inner.solve(problem)
        assert result.z is not None
        return SolverResult(-result.z, True, result.iterations, "solved")

    def solve_qp(self, qp: QP) -> SolverResult:  # pragma: no cover - not used here
        raise NotImplementedError


@pytest.mark.parametrize("problem", ["finger", "hand", "finger+tank"])
def test_a_feasible_answer_of_the_wrong_sign_is_rejected_on_the_hot_path(
        qp_solver: str, problem: str) -> None:
    solver = qp_solver
    case = make_case(3, 2, 1) if problem != "hand" else hand_case(3, 5)
    constraints: list[qr.Constraint] = [qr.ActuatorSaturation(1e3)]
    if problem == "finger+tank":  # a second box on the one actuator
        constraints.append(qr.EnergyTank(capacity=10.0, margin=2e-5))
    renderer = qr.Renderer(qr.ForceSpace(case.k), constraints, solver=solver)
    honest = qr.render(case.state, case.x_d, qr.ForceSpace(case.k), constraints,
                       solver="closed-form")
    assert np.max(np.abs(honest.tau_a)) > 1e-3
    renderer._backend = Flipped(renderer._backend)
    proxy = renderer.step(case.state, case.x_d)
    assert proxy.status is qr.Status.FALLBACK, proxy.message
    assert "command off the exact optimum" in proxy.message
    np.testing.assert_allclose(proxy.tau_a, honest.tau_a, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("problem", ["finger", "hand", "finger+tank", "finger, saturated"])
def test_the_closed_form_backends_wrong_answer_is_rejected_by_its_kkt_certificate(
        problem: str) -> None:
    """The closed-form backend's answer, negated (feasible, the command of the wrong sign),
    is refused by the KKT certificate computed from the problem's data alone (failed
    first: the closed-form backend's answers skipped the optimality check and the wrong
    sign went out as ok)."""
    case = make_case(3, 2, 1) if problem != "hand" else hand_case(3, 5)
    limit = 1e3 if problem != "finger, saturated" else 0.5
    constraints: list[qr.Constraint] = [qr.ActuatorSaturation(limit)]
    if problem == "finger+tank":
        constraints.append(qr.EnergyTank(capacity=10.0, margin=2e-5))
    # (OperationalSpace's rows have b ≠ 0: its negated answer breaks them, caught there;
    # its certificate is exercised below on random states)
    renderer = qr.Renderer(qr.ForceSpace(case.k), constraints, solver="closed-form")
    honest = renderer.step(case.state, case.x_d)
    assert honest.status is qr.Status.OK, honest.message  # the honest answer certifies
    assert np.max(np.abs(honest.tau_a)) > 1e-3
    renderer.reset()
    renderer._backend = Flipped(renderer._backend)
    proxy = renderer.step(case.state, case.x_d)
    assert proxy.status is qr.Status.FALLBACK, proxy.message
    assert "no optimality certificate" in proxy.message
    np.testing.assert_allclose(proxy.tau_a, honest.tau_a, rtol=1e-7, atol=1e-9)


def kkt_error_oracle(qp: QP, z: np.ndarray) -> float:
    """The numpy form of `qprender.guard.kkt_error()`, its oracle (np.linalg.lstsq
    for the multipliers)."""
    g = qp.P @ z + qp.q
    terms = np.abs(qp.P) @ np.abs(z) + np.abs(qp.q)
    r = qp.G.shape[0]
    side = np.zeros(0, dtype=np.int8)
    G_active = np.zeros((0, qp.d))
    if r:
        gz = qp.G @ z
        bound = np.maximum(np.where(np.isfinite(qp.upper), np.abs(qp.upper), 0.0),
                           np.where(np.isfinite(qp.lower), np.abs(qp.lower), 0.0))
        scale = np.maximum(bound, guard._row_scale(qp.G, z))
        tol = np.minimum(guard.FEAS_ATOL + guard.FEAS_RTOL * scale, guard.FEAS_CAP)
        up = np.isfinite(qp.upper) & (qp.upper - gz <= tol)
        lo = np.isfinite(qp.lower) & (gz - qp.lower <= tol)
        active = np.flatnonzero(up | lo)
        G_active = qp.G[active]
        side = np.where(up[active] & lo[active], 0, np.where(up[active], 1, -1)).astype(np.int8)
    p = qp.A.shape[0]
    keep = np.ones(side.size, dtype=bool)
    worst = np.inf
    for _ in range(side.size + 1):
        C = np.vstack((qp.A, G_active[keep]))
        if C.shape[0]:
            y = np.linalg.lstsq(C.T, -g, rcond=None)[0]
            residual = g + C.T @ y
            scale = terms + np.abs(C.T) @ np.abs(y)
        else:
            y, residual, scale = np.zeros(0), g, terms
        stationarity = float(np.max(np.abs(residual) / (guard.KKT_ATOL + guard.KKT_RTOL * scale),
                                    initial=0.0))
        signed = y[p:] * side[keep]  # ≥ 0 where the sign is right
        size = guard.KKT_ATOL + guard.KKT_RTOL * float(np.max(np.abs(y), initial=0.0))
        wrong = float(np.max(-signed, initial=0.0)) / size
        worst = max(stationarity, wrong)
        if not (wrong > 1.0) or not math.isfinite(worst):
            return worst
        keep[np.flatnonzero(keep)[int(np.argmin(signed))]] = False  # drop the worst row
    return worst


@settings(max_examples=300)
@given(case=cases(max_n=12), strategy=st.sampled_from(["force_space", "operational_space",
                                                       "actuator_space", "naive"]),
       limit=st.floats(0.01, 100.0))
def test_the_kkt_certificate_holds_for_every_closed_form_answer(case: Case, strategy: str,
                                                                limit: float) -> None:
    """On random states, every strategy, saturated (one actuator) or not: the closed
    form's answer certifies (kkt_error ≤ 1), and the same answer moved along a feasible direction by
    1e-3 of its size does not."""
    s = build_strategy({"name": strategy, "stiffness": case.k}, case.state.n, case.state.m,
                       user_stiffness=case.K_st)
    # the closed form clips exactly only one actuator at a time: saturation where m = 1
    constraints = [qr.ActuatorSaturation(limit)] if case.state.m == 1 else []
    renderer = qr.Renderer(s, constraints, solver="closed-form")
    proxy = renderer.step(case.state, case.x_d)
    if proxy.status is not qr.Status.OK:
        return  # degenerate or not separable: nothing certified as ok
    problem = renderer.build(case.state, case.x_d)
    qp = problem.qp
    assert guard.kkt_error(qp, proxy.z) <= 1.0
    assert kkt_error_oracle(qp, proxy.z) <= 1.0
    # a feasible move: within the null space of A and of the active rows
    rows = np.vstack((qp.A, qp.G))
    null = np.linalg.svd(rows)[2][np.linalg.matrix_rank(rows):] if rows.shape[0] else \
        np.eye(qp.d)
    if null.shape[0] == 0:
        return  # z is fixed by its rows: nothing else is feasible
    g = qp.P @ proxy.z + qp.q
    direction = null.T @ (null @ (qp.P @ null[0]))
    if np.linalg.norm(direction) < 1e-9 * max(np.linalg.norm(g), 1.0):
        return  # a flat direction of the objective: moving along it stays optimal
    moved = proxy.z + 1e-3 * max(float(np.max(np.abs(proxy.z))), 1e-6) * null[0]
    assert guard.kkt_error(qp, moved) > 1.0
    assert kkt_error_oracle(qp, moved) > 1.0
    # the kernel against its oracle, where neither is within 10 % of the verdict's edge
    for point in (proxy.z, moved):
        compiled, clear = guard.kkt_error(qp, point), kkt_error_oracle(qp, point)
        if abs(np.log(max(clear, 1e-300))) > 0.1:
            assert (compiled <= 1.0) == (clear <= 1.0), (compiled, clear)


def test_row_tolerance_is_capped_however_large_z_is() -> None:
    """A row of scale ‖g‖₁‖z‖∞ = 1e5 violated by 1e-4: relative tolerance alone (1e-2)
    would pass it."""
    qp = QP(np.eye(2), np.zeros(2), np.zeros((0, 2)), np.zeros(0),
            np.array([[100.0, 0.0]]), np.array([-np.inf]), np.array([1e5]))
    z = np.array([1e3 + 1e-6, 0.0])  # g z = 1e5 + 1e-4
    assert guard.inequality_violation(qp, z) == pytest.approx(1e-4 / guard.FEAS_CAP)
    assert guard.inequality_violation(qp, np.array([1e3, 0.0])) == 0.0


def test_only_the_row_check_catches_a_slightly_violated_rate_row() -> None:
    """τ just beyond the rate limit: its command is within the command check's tolerance
    of the exact one, so the inequality rows are what rejects it."""
    case = make_case(3, 2, 1)
    renderer = qr.Renderer(qr.ForceSpace(case.k), [qr.ActuatorRateLimit(0.5)])
    problem = renderer.build(case.state, case.x_d)
    exact = renderer.step(case.state, case.x_d)  # at the rate limit (from zero)
    assert abs(abs(exact.tau_a[0]) - 0.5) < 1e-12
    from qprender.projection import reduce_to_actuators

    reduction = reduce_to_actuators(problem, problem.closed_form())
    z = reduction.z_of(exact.tau_a * (1 + 2e-5))  # 1e-5 N beyond the row
    verdict = guard.check(problem, z)
    assert not verdict.ok and "inequality rows violated" in verdict.reason
    assert guard.command_error(problem, z, problem.actuator_map(z),
                               problem.closed_form) <= 1.0


# --- the row check against its oracle: the clear numpy expression it replaced -------------

def _oracle_equality(qp: QP, z: np.ndarray) -> float:
    if qp.A.shape[0] == 0:
        return 0.0
    res = np.abs(qp.A @ z - qp.b)
    scale = np.abs(qp.A).sum(axis=1) * float(np.abs(z).max(initial=0.0))
    tol = np.minimum(guard.FEAS_ATOL + guard.FEAS_RTOL * np.maximum(np.abs(qp.b), scale),
                     guard.FEAS_CAP)
    return float((res / tol).max())


def _oracle_inequality(qp: QP, z: np.ndarray) -> float:
    if qp.G.shape[0] == 0:
        return 0.0
    gz = qp.G @ z
    violation = np.maximum(gz - qp.upper, qp.lower - gz)
    up, lo = np.abs(qp.upper), np.abs(qp.lower)
    up[np.isinf(up)] = 0.0
    lo[np.isinf(lo)] = 0.0
    scale = np.abs(qp.G).sum(axis=1) * float(np.abs(z).max(initial=0.0))
    tol = np.minimum(guard.FEAS_ATOL + guard.FEAS_RTOL * np.maximum(np.maximum(up, lo), scale),
                     guard.FEAS_CAP)
    return max(float((violation / tol).max()), 0.0)


def _random_rows_qp(seed: int, d: int, p: int, r: int, near: bool) -> tuple[QP, np.ndarray]:
    """Rows at random scales; ``near`` puts z within a few tolerances of the bounds so that
    both passing and failing rows occur."""
    rng = np.random.default_rng(seed)
    z = rng.standard_normal(d) * 10.0 ** rng.uniform(-3, 3)
    A = rng.standard_normal((p, d)) * 10.0 ** rng.uniform(-2, 2, (p, 1))
    G = rng.standard_normal((r, d)) * 10.0 ** rng.uniform(-2, 2, (r, 1))
    G[rng.random(r) < 0.2] = 0.0
    jitter = 1e-8 if near else 1.0
    b = A @ z + rng.standard_normal(p) * jitter
    gz = G @ z
    lower = gz - np.abs(rng.standard_normal(r)) * jitter * rng.choice([-1.0, 1.0], r)
    upper = gz + np.abs(rng.standard_normal(r)) * jitter * rng.choice([-1.0, 1.0], r)
    lower[rng.random(r) < 0.3] = -np.inf
    upper[rng.random(r) < 0.3] = np.inf
    return QP(np.eye(d), np.zeros(d), A, b, G, lower, upper), z


@settings(max_examples=400, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), d=st.integers(1, 20), p=st.integers(0, 10),
       r=st.integers(0, 12), near=st.booleans())
def test_row_violations_equal_the_numpy_oracle(seed, d, p, r, near) -> None:
    qp, z = _random_rows_qp(seed, d, p, r, near)
    for fast, oracle in ((guard.equality_violation, _oracle_equality),
                         (guard.inequality_violation, _oracle_inequality)):
        got, want = fast(qp, z), oracle(qp, z)
        assert got == pytest.approx(want, rel=1e-12, abs=1e-300)
        assert (got <= 1.0) == (want <= 1.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, 1e308])
def test_row_violations_of_a_non_finite_or_overflowing_z_never_pass(bad) -> None:
    qp, z = _random_rows_qp(1, 3, 2, 3, near=False)
    z[1] = bad
    with np.errstate(over="ignore"):  # as inside Renderer.step
        assert not guard.equality_violation(qp, z) <= 1.0
        assert not guard.inequality_violation(qp, z) <= 1.0


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), size=st.integers(0, 12),
       spoil=st.sampled_from([None, np.nan, np.inf, -np.inf, 1e308]), strided=st.booleans())
def test_all_finite_equals_the_numpy_oracle(seed, size, spoil, strided) -> None:
    rng = np.random.default_rng(seed)
    v = rng.normal(size=2 * size) * 10.0 ** rng.uniform(-300, 300)
    if spoil is not None and size:
        v[rng.integers(0, 2 * size)] = spoil
    view = v[::2] if strided else v[:size]  # a strided view too: any layout
    assert guard.all_finite(view) == bool(np.isfinite(view).all())


def test_the_guard_takes_an_answer_of_any_float_dtype() -> None:
    """A backend's z in float32 (or a list) is checked like any other, never an error."""
    qp, z = _random_rows_qp(3, 3, 0, 0, near=False)
    problem = RenderProblem(qp=qp, actuator_map=AffineMap(np.eye(3), np.zeros(3)),
                            pose_map=None, gamma_d=np.zeros(3),
                            closed_form=lambda: ClosedForm(z))
    for answer in (z.astype(np.float32), z.tolist()):
        verdict = guard.check(problem, answer, optimal=False)
        assert verdict.ok, verdict.reason
