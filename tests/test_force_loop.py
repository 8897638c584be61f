"""The host's PI force loop (qprender.control.force_loop), against the law written out
step by step (docs/simulator.md): the duty is (K_P e + K_I ∫e dt) / v_max clipped to
[−1, 1]; the integral holds while the output saturates in the error's direction (anti-
windup); a non-finite error gives zero duty and leaves the integral alone. Tolerance:
1e-12 relative (the same arithmetic in another order)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr
from qprender.control import ForceLoop

DT = 1e-3
errors = st.lists(st.floats(-50.0, 50.0), min_size=1, max_size=60)


def oracle(kp: float, ki: float, vmax: float, es: list[float]) -> tuple[list[float], float]:
    """The loop on one actuator, written as the docs state it."""
    integral, duties = 0.0, []
    for e in es:
        trial = integral + e * DT
        v = kp * e + ki * trial
        if not (abs(v) > vmax and np.sign(v) == np.sign(e)):
            integral = trial
        duties.append(min(1.0, max(-1.0, (kp * e + ki * integral) / vmax)))
    return duties, integral


@settings(max_examples=200, deadline=None)
@given(kp=st.floats(0.0, 0.05), ki=st.floats(0.0, 20.0), vmax=st.floats(0.01, 0.2), es=errors)
def test_the_loop_is_the_stated_pi_law_with_conditional_integration(
        kp: float, ki: float, vmax: float, es: list[float]) -> None:
    loop = ForceLoop(kp, ki, vmax)
    got = [float(loop.update([e], [0.0], DT)[0]) for e in es]
    want, integral = oracle(kp, ki, vmax, es)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(loop.integral, [integral], rtol=1e-12, atol=1e-15)
    assert all(-1.0 <= d <= 1.0 for d in got)


def test_the_integral_does_not_wind_up_while_saturated() -> None:
    """500 ms of a 40 N error the duty cannot follow: the integral stays where saturation
    began, so the duty leaves saturation the first step the error reverses."""
    loop = ForceLoop(kp=0.002, ki=5.0, max_speed=0.05)
    for _ in range(500):
        assert loop.update([40.0], [0.0], DT)[0] == 1.0
    assert loop.integral[0] < 0.05 / 5.0  # never beyond what saturates the output
    assert loop.update([-10.0], [0.0], DT)[0] < 1.0


def test_a_non_finite_error_gives_zero_duty_and_keeps_the_integral() -> None:
    loop = ForceLoop(kp=0.001, ki=2.0, max_speed=0.05, m=2)
    loop.update([1.0, 2.0], [0.0, 0.0], DT)
    before = loop.integral
    for bad in (np.nan, np.inf, -np.inf):
        duty = loop.update([1.0, 2.0], [bad, 0.0], DT)
        assert np.array_equal(duty, [0.0, 0.0])
    assert np.array_equal(loop.integral, before)
    loop.reset()
    assert np.array_equal(loop.integral, [0.0, 0.0])


@pytest.mark.parametrize("kwargs,field", [
    ({"kp": -1.0}, "force_loop.kp"), ({"kp": np.nan}, "force_loop.kp"),
    ({"ki": np.inf}, "force_loop.ki"), ({"max_speed": 0.0}, "max_speed"),
    ({"max_speed": np.nan}, "max_speed")])
def test_gains_and_speed_that_cannot_work_are_refused_naming_the_field(
        kwargs: dict[str, float], field: str) -> None:
    args = {"kp": 0.001, "ki": 1.0, "max_speed": 0.05} | kwargs
    with pytest.raises(qr.ConfigurationError) as err:
        ForceLoop(**args)
    assert err.value.field == field
