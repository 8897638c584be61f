"""The renderer (qprender/render.py): what it refuses at construction, that ``build`` is
pure, that ``render`` is one fresh ``Renderer.step``, and how ``step`` treats a backend
that raises, fails or claims a wrong answer (never trusted: the guard decides, and the
fallback is the closed form projected onto the constraints)."""

from __future__ import annotations

import numpy as np
import pytest

import qprender as qr
from qprender.solvers.base import SolverResult

from .generators import make_case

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
