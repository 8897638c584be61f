"""The passivity observer (energy from position increments) and the energy rows' bounds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr
from qprender.constraints.observer import (
    FORCE_FLOOR,
    PassivityObserver,
    increment,
    increment_bounds,
    rated_margin,
    sensor_margin,
)


def state(dq: float | list[float], dt: float = 1e-3) -> qr.RenderState:
    """A one-actuator state whose stroke moved ``dq`` [m] over the last period."""
    dq = np.atleast_1d(np.asarray(dq, dtype=float))
    m = dq.size
    n = m + 1
    J = np.eye(n) + 0.1
    return qr.RenderState(np.full(n, 0.2), J[:, :m], J[:, m:], qdot_a=dq / dt, dt=dt)


def test_the_energy_is_booked_from_increments_as_computed_by_hand() -> None:
    """τ_{k−1}·(q_k − q_{k−1}) step by step: 2 N over +10 µm delivers 20 µJ, −3 N over
    +10 µm absorbs 30 µJ, 4 N over −5 µm absorbs 20 µJ, 1 N over 0 books nothing."""
    obs = PassivityObserver()
    booked = [obs.book(state(dq), np.array([tau]))
              for tau, dq in ((2.0, 10e-6), (-3.0, 10e-6), (4.0, -5e-6), (1.0, 0.0))]
    np.testing.assert_allclose(booked, [20e-6, -30e-6, -20e-6, 0.0], rtol=1e-12, atol=1e-18)
    assert obs.delivered == pytest.approx(20e-6, rel=1e-12)
    assert obs.absorbed == pytest.approx(50e-6, rel=1e-12)
    assert obs.net == pytest.approx(-30e-6, rel=1e-12) and obs.steps == 4


def test_noise_on_a_constant_force_telescopes() -> None:
    """A stroke at rest read with noise: each increment is noise, but under a constant
    force the booked energy is τ (n_K − n_0), bounded, not a random walk."""
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 5e-6, 10_001)
    obs = PassivityObserver()
    for k in range(1, noise.size):
        obs.book(state(noise[k] - noise[k - 1]), np.array([3.0]))
    assert obs.net == pytest.approx(3.0 * (noise[-1] - noise[0]), rel=1e-9, abs=1e-15)
    assert obs.delivered > 10 * abs(obs.net)  # the flows were large, the net is not


def test_the_trend_is_the_mean_of_the_last_window_and_widens_while_it_fills() -> None:
    obs = PassivityObserver(window=3)
    margin = np.array([1e-6])
    d, delta = obs.trend(1, margin)
    assert d[0] == 0.0 and np.isinf(delta[0])  # nothing booked: no trust at all
    for dq in (1e-6, 2e-6):
        obs.book(state(dq), np.zeros(1))
    d, delta = obs.trend(1, margin)
    assert d[0] == pytest.approx(1.5e-6) and delta[0] == pytest.approx(1.5e-6)
    for dq in (3e-6, 4e-6, 5e-6):
        obs.book(state(dq), np.zeros(1))
    d, delta = obs.trend(1, margin)
    assert d[0] == pytest.approx(4e-6, rel=1e-12) and delta[0] == pytest.approx(1e-6)
    untrended = PassivityObserver()  # window 0: no prediction, the margin as given
    untrended.book(state(7e-6), np.zeros(1))
    d, delta = untrended.trend(1, margin)
    assert d[0] == 0.0 and delta[0] == 1e-6


def test_the_running_sum_does_not_drift() -> None:
    rng = np.random.default_rng(1)
    steps = rng.normal(0.0, 1e-5, 5000)
    obs = PassivityObserver(window=7)
    for dq in steps:
        obs.book(state(dq), np.zeros(1))
    d, _ = obs.trend(1, np.array([1.0]))
    assert d[0] == pytest.approx(np.mean(steps[-7:]), rel=1e-12, abs=1e-20)


@settings(max_examples=400)
@given(d=st.floats(-1e-4, 1e-4), delta=st.floats(1e-7, 1e-4), budget=st.floats(0.0, 1e-2),
       where=st.floats(-1.0, 1.0))
def test_a_force_within_the_bounds_never_delivers_more_than_the_budget(
        d: float, delta: float, budget: float, where: float) -> None:
    """Every τ in [lo, hi] and every increment within δ of d: τ·Δq ≤ b; the bounds are
    tight (an endpoint reaches b at the worst increment) and always hold 0."""
    lo, hi = increment_bounds(np.array([d]), np.array([delta]), np.array([budget]))
    assert lo[0] <= 0.0 <= hi[0]
    tol = 1e-12 * max(budget, 1e-300) + 1e-300
    for tau in (lo[0], hi[0]):
        if np.isfinite(tau):
            worst = max(tau * (d + delta), tau * (d - delta))
            assert worst <= budget + tol
            if tau != 0.0:  # tight, unless the bound fell under the force floor
                assert worst == pytest.approx(budget, rel=1e-9, abs=1e-300)
            else:
                assert budget / (abs(d) + delta) < 2 * FORCE_FLOOR or budget == 0.0
    for tau in (lo[0], hi[0], 0.5 * (lo[0] + hi[0]) if np.isfinite(lo[0] + hi[0]) else 0.0):
        if np.isfinite(tau):
            assert tau * (d + where * delta) <= budget + tol


def test_bounds_without_a_prediction_are_a_force_limit_that_scales_with_the_budget() -> None:
    lo, hi = increment_bounds(np.zeros(2), np.array([2e-5, 1e-5]), np.array([1e-3, 0.0]))
    np.testing.assert_allclose(hi, [50.0, 0.0])
    np.testing.assert_allclose(lo, [-50.0, 0.0])
    # an unbounded error (nothing booked yet): no force
    lo, hi = increment_bounds(np.zeros(1), np.array([np.inf]), np.array([1.0]))
    assert lo[0] == 0.0 and hi[0] == 0.0


def test_margins() -> None:
    assert rated_margin(0.02, 1e-3) == pytest.approx(2e-5)
    # two readings of σ = 5 µm, r = 10 µm, over 20 periods: 3·√(2(25 + 100/12))/20 µm
    assert sensor_margin(1e-5, 5e-6, 20) == pytest.approx(
        3 * np.sqrt(2 * (25e-12 + 1e-10 / 12)) / 20, rel=1e-12)


def test_the_increment_needs_a_velocity_and_a_period() -> None:
    s = qr.RenderState([0.1, 0.2], [[60.0], [-10.0]], [[1.8], [-10.0]])
    with pytest.raises(qr.ConfigurationError, match="qdot_a"):
        increment(s)
    with pytest.raises(qr.ConfigurationError, match="window"):
        PassivityObserver(window=-1)
