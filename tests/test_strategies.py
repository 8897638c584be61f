"""Every strategy × every available solver: the equality-only QP is the closed form.

Tolerances: ‖γ_r(QP) − γ_r(closed form)‖∞ ≤ 1e-6 ‖γ_d‖∞ and
‖J_pᵀ γ_r‖∞ ≤ 1e-9 · max(1, ‖J_p‖∞ ‖γ_r‖∞); the solver's answer must pass the output guard
(status OK), so a fallback cannot make the test pass.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

import qprender as qr

from .conftest import record_deviation
from .generators import STRATEGIES, Case, cases, closed_form_torque, strategy_for


@pytest.mark.parametrize("strategy_name", STRATEGIES)
@settings(max_examples=300)
@given(case=cases(max_n=15))
def test_equality_qp_matches_closed_form(strategy_name: str, solver: str, case: Case) -> None:
    strategy = strategy_for(strategy_name, case)
    proxy = qr.render(case.state, case.x_d, strategy, solver=solver, verify=True)
    assert proxy.status is qr.Status.OK, proxy.message
    _, gamma_ref = closed_form_torque(strategy, case)
    scale = float(np.max(np.abs(proxy.gamma_d)))
    deviation = float(np.max(np.abs(proxy.gamma_r - gamma_ref))) / scale
    record_deviation(solver, deviation)
    assert deviation <= 1e-6
    J_p = case.state.J_p
    if J_p.shape[1]:
        residual = float(np.max(np.abs(J_p.T @ proxy.gamma_r)))
        assert residual <= 1e-9 * max(1.0, np.abs(J_p).max() * np.abs(proxy.gamma_r).max())


@settings(max_examples=300)
@given(case=cases(max_n=15, underactuated=True))
def test_force_space_no_renderable_torque_is_closer(case: Case) -> None:
    """γ* minimises ‖γ − γ_d‖ over null(J_pᵀ): random renderable torques are never closer."""
    import scipy.linalg as sla

    proxy = qr.render(case.state, case.x_d, qr.ForceSpace(case.k), solver="closed-form")
    # γ_r = γ* up to the round-off of the J⁻ᵀ solve (cond(J) ≤ ~3e3 here)
    np.testing.assert_allclose(proxy.gamma_r, proxy.z, rtol=0, atol=1e-9 * np.abs(proxy.z).max())
    best = np.linalg.norm(proxy.gamma_r - proxy.gamma_d)
    N = sla.null_space(case.state.J_p.T)
    rng = np.random.default_rng(case.seed)
    for _ in range(20):
        for spread in (1e-3, 1.0):
            other = proxy.gamma_r + spread * np.abs(proxy.gamma_d).max() * (
                N @ rng.standard_normal(N.shape[1]))
            assert np.linalg.norm(other - proxy.gamma_d) >= best * (1 - 1e-12)


@settings(max_examples=300)
@given(case=cases(max_n=15, underactuated=True))
def test_operational_space_no_feasible_pose_is_closer(case: Case) -> None:
    """x* minimises ‖x − x_d‖ over x + null(J_pᵀK_st): random feasible poses are never closer."""
    import scipy.linalg as sla

    proxy = qr.render(case.state, case.x_d, qr.OperationalSpace(case.k, case.K_st),
                      solver="closed-form")
    assert proxy.x is not None
    A = case.state.J_p.T @ case.K_st
    assert np.abs(A @ (proxy.x - case.state.x)).max() <= 1e-9 * max(1.0, np.abs(A).max())
    best = np.linalg.norm(proxy.x - case.x_d)
    N = sla.null_space(A)
    rng = np.random.default_rng(case.seed)
    for _ in range(20):
        for spread in (1e-3, 1.0):
            other = proxy.x + spread * (N @ rng.standard_normal(N.shape[1]))
            assert np.linalg.norm(other - case.x_d) >= best * (1 - 1e-12)


@pytest.mark.parametrize("strategy_name", STRATEGIES)
@settings(max_examples=100)
@given(case=cases(max_n=15))
def test_rendered_torque_is_what_the_device_produces(strategy_name: str, case: Case) -> None:
    """γ_r = J⁻ᵀ[τ_a; 0]: the passive joints carry no torque for every strategy."""
    proxy = qr.render(case.state, case.x_d, strategy_for(strategy_name, case))
    tau = case.state.J.T @ proxy.gamma_r
    np.testing.assert_allclose(tau[: case.m], proxy.tau_a, rtol=1e-9,
                               atol=1e-9 * np.abs(proxy.tau_a).max())
    assert np.abs(tau[case.m:]).max(initial=0.0) <= 1e-9 * max(1.0, np.abs(proxy.tau_a).max())


def test_fully_actuated_force_space_renders_the_desired_torque(solver: str) -> None:
    """m = n: the constraint vanishes and every strategy's proxy is the desired torque."""
    rng = np.random.default_rng(3)
    J = rng.standard_normal((3, 3)) + 3 * np.eye(3)
    state = qr.RenderState(np.zeros(3), J)
    x_d = np.array([0.1, -0.2, 0.3])
    proxy = qr.render(state, x_d, qr.ForceSpace(2.0), solver=solver, verify=True)
    assert proxy.status is qr.Status.OK
    np.testing.assert_allclose(proxy.gamma_r, 2.0 * x_d, rtol=1e-7)
    proxy = qr.render(state, x_d, qr.OperationalSpace(2.0, np.eye(3)), solver="daqp")
    np.testing.assert_allclose(proxy.x, x_d, rtol=1e-9)


@settings(max_examples=100)
@given(case=cases(max_n=8, underactuated=True))
def test_proxy_torque(case: Case) -> None:
    """γ* is what each strategy calls its proxy torque: ForceSpace renders it exactly;
    OperationalSpace's is K_i (x* − x); ActuatorSpace and Naive have none."""
    fs = qr.render(case.state, case.x_d, qr.ForceSpace(case.k), solver="daqp")
    assert fs.gamma_star is not None
    np.testing.assert_allclose(fs.gamma_star, fs.gamma_r, rtol=0,
                               atol=1e-9 * np.abs(fs.gamma_r).max())
    op = qr.render(case.state, case.x_d, qr.OperationalSpace(case.k, case.K_st), solver="daqp")
    assert op.gamma_star is not None and op.x is not None
    np.testing.assert_allclose(op.gamma_star, case.k * (op.x - case.state.x), rtol=1e-12)
    assert qr.render(case.state, case.x_d, qr.ActuatorSpace(case.k)).gamma_star is None
