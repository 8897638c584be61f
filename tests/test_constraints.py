"""Constraints: exact clipped solutions, rows that hold on every output, clear errors.

Row tolerance (as the output guard): violation ≤ 1e-9 + 1e-7·max(1, |bound|) in the row's
units (N for actuator rows, rad for pose rows).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr

from .conftest import record_deviation
from .generators import STRATEGIES, Case, closed_form_torque, hand_case, make_case, strategy_for

#: Within this relative band of |τ_cf| = limit the saturation row is weakly active (zero
#: multiplier, no strict complementarity): interior-point solvers then lose accuracy, the
#: guard rejects their answer and the renderer falls back to the exact clipped closed form.
WEAKLY_ACTIVE_BAND = 1e-3


def weakly_active(tau_cf: float, limit: float) -> bool:
    return abs(abs(tau_cf) - limit) <= WEAKLY_ACTIVE_BAND * limit


def row_tol(bound: np.ndarray | float) -> np.ndarray:
    return 1e-9 + 1e-7 * np.maximum(1.0, np.abs(bound))


def assert_saturation_holds(tau: np.ndarray, limit: np.ndarray) -> None:
    assert np.all(np.abs(tau) <= limit + row_tol(limit))


def smooth_sequence(seed: int, steps: int) -> list[Case]:
    """A one-finger trajectory at 1 kHz: J, x and x_d vary smoothly (warm start as used)."""
    rng = np.random.default_rng(seed)
    base = make_case(seed, 2, 1)
    J0 = base.state.J
    dJ = 0.05 * rng.standard_normal((2, 2)) * np.abs(J0)
    cases = []
    for i in range(steps):
        t = i * 1e-3
        J = J0 + dJ * np.sin(2 * np.pi * 2 * t)
        x = base.state.x + 0.2 * np.sin(2 * np.pi * 1.5 * t + np.array([0.0, 0.7]))
        x_d = x + 0.4 * np.sin(2 * np.pi * 3 * t + np.array([0.3, 1.9]))
        state = qr.RenderState(x, J[:, :1], J[:, 1:], qdot_a=[0.01], dt=1e-3)
        cases.append(Case(state, x_d, base.k, base.K_st, seed))
    return cases


@pytest.mark.parametrize("strategy_name", STRATEGIES)
def test_saturation_one_finger_matches_exact_clip_along_a_trajectory(strategy_name: str,
                                                                     solver: str) -> None:
    """n=2, m=1: the feasible set is a segment, the answer is the clipped closed form.
    One renderer over 300 nearby states, so warm starts are exercised; the limit is set so
    that about half of the states saturate."""
    cases = smooth_sequence(7, 300)
    strategy = strategy_for(strategy_name, cases[0])
    taus = np.array([closed_form_torque(strategy, c)[0][0] for c in cases])
    limit = float(np.median(np.abs(taus)))
    renderer = qr.Renderer(strategy, [qr.ActuatorSaturation(limit)], solver=solver, verify=True)
    saturated = 0
    for case, tau_cf in zip(cases, taus, strict=True):
        proxy = renderer.step(case.state, case.x_d)
        if weakly_active(tau_cf, limit):
            assert proxy.status in (qr.Status.OK, qr.Status.FALLBACK), proxy.message
        else:
            assert proxy.status is qr.Status.OK, proxy.message
        expected = np.clip(tau_cf, -limit, limit)
        saturated += abs(tau_cf) > limit
        deviation = abs(proxy.tau_a[0] - expected) / max(abs(tau_cf), 1e-12)
        record_deviation(f"{solver} (saturated)", deviation)
        assert deviation <= 1e-6
        assert_saturation_holds(proxy.tau_a, np.array([limit]))
    assert 0.3 * len(cases) < saturated < 0.7 * len(cases)


@settings(max_examples=100)
@given(seed=st.integers(0, 2**32 - 1),
       fraction=st.floats(0.2, 1.8).filter(lambda f: abs(f - 1.0) > WEAKLY_ACTIVE_BAND))
def test_saturation_random_states_fresh_renderer(solver: str, seed: int, fraction: float) -> None:
    case = make_case(seed, 2, 1)
    strategy = qr.ForceSpace(case.k)
    tau_cf = closed_form_torque(strategy, case)[0]
    limit = max(fraction * abs(float(tau_cf[0])), 1e-6)
    proxy = qr.render(case.state, case.x_d, strategy, [qr.ActuatorSaturation(limit)],
                      solver=solver, verify=True)
    assert proxy.status is qr.Status.OK, proxy.message
    np.testing.assert_allclose(proxy.tau_a, np.clip(tau_cf, -limit, limit), rtol=1e-6)
    assert_saturation_holds(proxy.tau_a, np.array([limit]))


@pytest.mark.parametrize("seed", range(20))
def test_weakly_active_saturation_still_gives_the_exact_clip(solver: str, seed: int) -> None:
    """limit = |τ_cf| exactly: the solver's answer or the fallback, the command is exact."""
    case = make_case(seed, 2, 1)
    strategy = qr.ForceSpace(case.k)
    tau_cf = closed_form_torque(strategy, case)[0]
    limit = abs(float(tau_cf[0]))
    proxy = qr.render(case.state, case.x_d, strategy, [qr.ActuatorSaturation(limit)],
                      solver=solver, verify=True)
    assert proxy.status in (qr.Status.OK, qr.Status.FALLBACK), proxy.message
    np.testing.assert_allclose(proxy.tau_a, tau_cf, rtol=1e-6)
    assert_saturation_holds(proxy.tau_a, np.array([limit]))


#: Interior-point solvers end within ~1e-7 relative of the optimum on badly scaled
#: multi-actuator problems: at the guard's 1e-7 verify tolerance a few of their answers are
#: rejected (then the exact fallback is sent). Active-set solvers must never be rejected.
#: Solvers whose "solved" answer the guard may reject now and then on a badly scaled hand
#: state (interior point, and OSQP's ADMM: 1 of 400 native answers here, seed 73913 of the
#: test below): the command is then the exact fallback. Their rejections are counted
#: below; the active-set solvers and the closed form must answer every state.
APPROXIMATE = {"clarabel", "qpsolvers:clarabel", "piqp", "proxqp", "osqp", "qpsolvers:osqp"}


@pytest.mark.parametrize("strategy_name", STRATEGIES)
@settings(max_examples=50)
@given(seed=st.integers(0, 2**32 - 1))
def test_hand_saturation_separates_per_finger(strategy_name: str, solver: str, seed: int) -> None:
    """Five one-actuator fingers, block-diagonal: per-finger clipping is exact, and the
    command always equals it (solver answer, or the fallback for an approximate solver's
    answer the guard rejected)."""
    case = hand_case(seed, fingers=5)
    strategy = strategy_for(strategy_name, case)
    tau_cf = closed_form_torque(strategy, case)[0]
    limit = 0.6 * np.abs(tau_cf) + 1e-9
    proxy = qr.render(case.state, case.x_d, strategy, [qr.ActuatorSaturation(limit)],
                      solver=solver, verify=True)
    if solver in APPROXIMATE:
        assert proxy.status in (qr.Status.OK, qr.Status.FALLBACK), proxy.message
    else:
        assert proxy.status is qr.Status.OK, proxy.message
    # 1e-6 relative to the command's scale ‖τ_cf‖∞ (as the spec), not per element
    np.testing.assert_allclose(proxy.tau_a, np.clip(tau_cf, -limit, limit), rtol=0,
                               atol=1e-6 * np.abs(tau_cf).max())
    assert_saturation_holds(proxy.tau_a, limit)


@pytest.mark.parametrize("solver", sorted(APPROXIMATE & set(qr.available_solvers())))
def test_rejections_of_approximate_solvers_are_rare(solver: str) -> None:
    """Over 100 hand states × 4 strategies, at most 2 % of an interior-point or ADMM
    solver's answers are rejected by the guard, and every emitted command is the exact
    clip."""
    rejected = total = 0
    for seed in range(100):
        case = hand_case(10_000 + seed, fingers=5)
        for name in STRATEGIES:
            strategy = strategy_for(name, case)
            tau_cf = closed_form_torque(strategy, case)[0]
            limit = 0.6 * np.abs(tau_cf) + 1e-9
            proxy = qr.render(case.state, case.x_d, strategy, [qr.ActuatorSaturation(limit)],
                              solver=solver, verify=True)
            total += 1
            rejected += proxy.status is not qr.Status.OK
            np.testing.assert_allclose(proxy.tau_a, np.clip(tau_cf, -limit, limit), rtol=0,
                                       atol=1e-6 * np.abs(tau_cf).max())
            assert_saturation_holds(proxy.tau_a, limit)
    assert rejected <= 0.02 * total


def test_closed_form_refuses_coupled_rows_and_names_solvers() -> None:
    case = make_case(1, 4, 2)  # a generic device: its actuators share joints
    renderer = qr.Renderer(qr.ForceSpace(case.k), [qr.ActuatorSaturation(1e-6)],
                           solver="closed-form")
    with pytest.raises(qr.UnsupportedProblem, match="daqp"):
        renderer.step(case.state, case.x_d)


def test_the_energy_rows_are_a_box_that_the_closed_form_clips(solver: str) -> None:
    """The tank's rows bound each τ_i alone: on a five-finger hand every solver, the
    closed form's exact clip included, gives the same command, within the rows."""
    case = hand_case(3, fingers=5)
    m = case.state.m
    state = qr.RenderState(case.state.x, case.state.J_a, case.state.J_p,
                           qdot_a=np.zeros(m), dt=1e-3)
    tank = qr.EnergyTank(capacity=1e-4, margin=2e-5)
    proxy = qr.render(state, case.x_d, qr.ForceSpace(case.k), [tank], solver=solver,
                      verify=True)
    assert proxy.status is qr.Status.OK, proxy.message
    limit = tank.budget / m / 2e-5
    assert np.all(np.abs(proxy.tau_a) <= limit * (1 + 1e-6))
    reference = qr.render(state, case.x_d, qr.ForceSpace(case.k),
                          [qr.EnergyTank(capacity=1e-4, margin=2e-5)], solver="closed-form")
    np.testing.assert_allclose(proxy.tau_a, reference.tau_a, rtol=1e-6, atol=1e-9 * limit)


@pytest.mark.parametrize("solver", ["daqp", "osqp", "clarabel", "qpsolvers:daqp"])
@settings(max_examples=60)
@given(seed=st.integers(0, 2**32 - 1), m=st.integers(2, 5))
def test_coupled_saturation_on_a_generic_device(solver: str, seed: int, m: int) -> None:
    """A generic (not block-diagonal) device with several actuators: the rows couple, so the
    answer is checked by the KKT certificate of the guard and the rows on the output."""
    case = make_case(seed, m + 2, m)
    strategy = qr.ForceSpace(case.k)
    tau_cf = closed_form_torque(strategy, case)[0]
    limit = 0.5 * np.abs(tau_cf) + 1e-6
    proxy = qr.render(case.state, case.x_d, strategy, [qr.ActuatorSaturation(limit)],
                      solver=solver, verify=True)
    assert proxy.status is qr.Status.OK, proxy.message
    assert_saturation_holds(proxy.tau_a, limit)
    reference = qr.render(case.state, case.x_d, strategy, [qr.ActuatorSaturation(limit)],
                          solver="daqp", verify=True)
    np.testing.assert_allclose(proxy.tau_a, reference.tau_a, rtol=1e-6,
                               atol=1e-7 * np.abs(tau_cf).max())


def test_rate_limit_holds_and_ramps_from_zero(solver: str) -> None:
    cases = smooth_sequence(11, 60)
    step = 0.05
    renderer = qr.Renderer(qr.ForceSpace(cases[0].k),
                           [qr.ActuatorRateLimit(step), qr.ActuatorSaturation(50.0)],
                           solver=solver, verify=True)
    previous = np.zeros(1)
    for case in cases:
        proxy = renderer.step(case.state, case.x_d)
        assert proxy.status is qr.Status.OK, proxy.message
        assert np.all(np.abs(proxy.tau_a - previous) <= step + row_tol(step))
        previous = proxy.tau_a
    assert abs(previous[0]) > step  # it did move, step by step


@pytest.mark.parametrize("solver", [s for s in ("closed-form", "daqp", "osqp", "clarabel",
                                                 "quadprog") if s in qr.available_solvers()])
@settings(max_examples=100)
@given(seed=st.integers(0, 2**32 - 1))
def test_proxy_joint_limits_hold_on_the_proxy_pose(solver: str, seed: int) -> None:
    case = make_case(seed, 2, 1)
    x = case.state.x
    lower, upper = x - 0.05, x + 0.05  # the current pose is inside: always feasible
    proxy = qr.render(case.state, case.x_d, qr.OperationalSpace(case.k, case.K_st),
                      [qr.ProxyJointLimits(lower, upper)], solver=solver, verify=True)
    assert proxy.status is qr.Status.OK, proxy.message
    assert proxy.x is not None
    assert np.all(proxy.x >= lower - row_tol(lower)) and np.all(proxy.x <= upper + row_tol(upper))
    A = case.state.J_p.T @ case.K_st
    assert np.abs(A @ (proxy.x - x)).max() <= 1e-9 * max(1.0, np.abs(A).max())


@pytest.mark.parametrize("strategy", [qr.ForceSpace(1.0), qr.ActuatorSpace(1.0), qr.Naive(1.0)])
def test_proxy_joint_limits_need_a_pose_variable(strategy: qr.Strategy) -> None:
    with pytest.raises(qr.ConfigurationError, match="no pose variable") as err:
        qr.Renderer(strategy, [qr.ProxyJointLimits([0.0, 0.0], [0.5, 0.5])])
    assert err.value.field == "constraints[0]"


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: qr.ActuatorSaturation(-1.0), "limit"),
        (lambda: qr.ActuatorSaturation(float("nan")), "limit"),
        (lambda: qr.ActuatorRateLimit(0.0), "max_step"),
        (lambda: qr.ProxyJointLimits([0.0, 1.0], [0.5, 0.5]), "upper"),
        (lambda: qr.ProxyJointLimits([0.0], [0.5, 0.5]), "lower"),
        (lambda: qr.EnergyTank(capacity=0.0, margin=1e-5), "capacity"),
        (lambda: qr.EnergyTank(capacity=1.0, initial=2.0, margin=1e-5), "initial"),
        (lambda: qr.EnergyTank(capacity=1.0, minimum=1.0, margin=1e-5), "minimum"),
        (lambda: qr.EnergyTank(capacity=1.0, margin=0.0), "margin"),
        (lambda: qr.EnergyTank(capacity=1.0, margin=1e-5, window=-1), "window"),
        (lambda: qr.PassivityController(0.0, 25.0, 10.0, trend_margin=1e-6), "margin"),
        (lambda: qr.PassivityController(2e-5, 25.0, 10.0, trend_margin=-1.0),
         "trend_margin"),
        (lambda: qr.PassivityController(2e-5, 25.0, 0.0, trend_margin=1e-6), "damping"),
        (lambda: qr.PassivityController(2e-5, 25.0, 1.0, trend_margin=1e-6, window=0),
         "window"),
        (lambda: qr.ForceSpace(stiffness=-1.0), "stiffness"),
        (lambda: qr.ForceSpace(stiffness="soft"), "stiffness"),
        (lambda: qr.ActuatorSpace(1.0, actuator_stiffness=0.0), "actuator_stiffness"),
        (lambda: qr.OperationalSpace(1.0, [[1.0, 2.0]]), "user_stiffness"),
    ],
)
def test_bad_parameters_name_the_field(factory, field: str) -> None:
    with pytest.raises(qr.ConfigurationError) as err:
        factory()
    assert err.value.field == field
    assert field in str(err.value)


class TestEnergyTank:
    def state(self, qdot: float, dt: float = 1e-3) -> qr.RenderState:
        return qr.RenderState([0.1, 0.2], [[60.0], [-10.0]], [[1.8], [-10.0]],
                              qdot_a=[qdot], dt=dt)

    def test_bookkeeping_drain_refill_cap(self) -> None:
        tank = qr.EnergyTank(capacity=1.0, initial=0.5, margin=2e-5)
        tank.observe(self.state(0.1), np.array([2.0]))  # 2 N over a 0.1 mm increment
        assert tank.energy == pytest.approx(0.5 - 2e-4)
        assert tank.delivered == pytest.approx(2e-4)
        tank.observe(self.state(-0.1), np.array([2.0]))  # the user pushes back: refill
        assert tank.energy == pytest.approx(0.5)
        assert tank.absorbed == pytest.approx(2e-4)
        tank.observe(self.state(-1.0, dt=1.0), np.array([5.0]))  # 5 J absorbed: capped
        assert tank.energy == 1.0

    @pytest.mark.parametrize("solver", ["closed-form", "daqp", "osqp", "clarabel"])
    def test_device_never_delivers_more_than_stored(self, solver: str) -> None:
        """A finger moving with the device's push at the largest stroke per period: the
        tank runs dry, the command goes to zero; delivered ≤ initial + absorbed."""
        initial, margin = 2e-3, 2e-5
        renderer = qr.Renderer(qr.ForceSpace(2.0),
                               [qr.EnergyTank(capacity=0.01, initial=initial, margin=margin)],
                               solver=solver, verify=True)
        tank = renderer.tank
        assert tank is not None
        x_d = [0.6, 0.5]
        for _ in range(400):
            proxy = renderer.step(self.state(margin / 1e-3), x_d)
            assert proxy.status is qr.Status.OK, proxy.message
            budget = tank.budget
            assert float(proxy.tau_a @ [margin]) <= budget + row_tol(budget)
            assert proxy.energy == tank.energy
        assert tank.delivered <= initial + tank.absorbed + 1e-12
        assert tank.budget == pytest.approx(0.0, abs=1e-9)
        assert abs(proxy.tau_a[0]) < 1e-6  # dry: no more pushing along the motion

    @settings(max_examples=60, deadline=None)
    @given(seed=st.integers(0, 2**32 - 1))
    def test_passive_for_any_motion_within_the_margin(self, seed: int) -> None:
        """Random targets and random increments within δ: the net work of the commands
        never exceeds the initial level (the tank's promise), whatever the motion."""
        rng = np.random.default_rng(seed)
        initial, margin = 1e-3, 2e-5
        renderer = qr.Renderer(qr.Naive(3.0), [qr.EnergyTank(0.01, initial, margin=margin)],
                               solver="closed-form")
        tank = renderer.tank
        assert tank is not None
        work = 0.0
        tau = np.zeros(1)
        for _ in range(300):
            dq = rng.uniform(-margin, margin)
            work += float(tau[0] * dq)  # what the last command did over this period
            proxy = renderer.step(self.state(dq / 1e-3), rng.uniform(-1.0, 1.0, 2))
            tau = proxy.tau_a
            assert work <= initial + 1e-12  # net work never above what was stored
            assert tank.energy >= -1e-12

    def test_the_applied_command_is_what_gets_booked(self) -> None:
        """The safety filter may send less than the renderer asked: the tank books what
        was sent (Renderer.applied), not the renderer's own answer."""
        renderer = qr.Renderer(qr.ForceSpace(2.0), [qr.EnergyTank(1.0, margin=2e-5)])
        tank = renderer.tank
        assert tank is not None
        proxy = renderer.step(self.state(0.0), [0.6, 0.5])
        assert abs(proxy.tau_a[0]) > 0.1
        renderer.applied(np.zeros(1))  # e.g. the engage ramp sent nothing
        renderer.step(self.state(0.01), [0.6, 0.5])
        assert tank.delivered == 0.0 and tank.absorbed == 0.0
        renderer.step(self.state(0.01), [0.6, 0.5])  # no applied(): its own answer
        assert tank.delivered + tank.absorbed > 0.0

    def test_tank_needs_velocity_and_period(self) -> None:
        renderer = qr.Renderer(qr.ForceSpace(1.0), [qr.EnergyTank(capacity=1.0, margin=1e-5)])
        state = qr.RenderState([0.1, 0.2], [[60.0], [-10.0]], [[1.8], [-10.0]])
        with pytest.raises(qr.ConfigurationError, match="qdot_a"):
            renderer.step(state, [0.3, 0.3])


@pytest.mark.parametrize("bad", ["nan-target", "lying-solver"])
def test_the_rate_limit_holds_across_a_fallback_to_zero(bad: str) -> None:
    """An invalid target or an answer the guard rejects: the command goes to zero at most
    max_step per step, not at once (the rate limit's previous command is what was emitted)."""
    from qprender.solvers.base import Backend, SolverResult

    case = make_case(0, 2, 1)
    renderer = qr.Renderer(qr.ForceSpace(200.0), [qr.ActuatorSaturation(25.0),
                                                  qr.ActuatorRateLimit(0.5)])
    x_d = case.x_d
    taus = [renderer.step(case.state, x_d).tau_a[0] for _ in range(60)]
    assert abs(taus[-1]) > 5.0  # built up at 0.5 per step
    if bad == "lying-solver":
        class Liar(Backend):
            name = "liar"

            def solve_qp(self, qp: Any) -> SolverResult:
                return SolverResult(np.full(qp.d, np.nan), True)

        renderer._backend = Liar()  # every answer rejected: the projected fallback
    prev = taus[-1]
    for _ in range(5):
        proxy = renderer.step(case.state, np.full(2, np.nan) if bad == "nan-target" else x_d)
        tau = proxy.tau_a[0]
        assert abs(tau - prev) <= 0.5 + 1e-12
        if bad == "nan-target":  # no answer at all: towards zero, at the rate limit
            assert proxy.status is qr.Status.INVALID_INPUT and abs(tau) == abs(prev) - 0.5
        else:  # every answer rejected: the projected closed form, within the rate rows
            assert proxy.status is qr.Status.FALLBACK
        prev = tau
