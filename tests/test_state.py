"""RenderState: the validating constructor and the control loop's trusted one."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr
from qprender.errors import InvalidStateError

J_A = np.array([[60.0], [-10.0]])
J_P = np.array([[1.8], [-10.0]])


def _arrays(n: int = 3, m: int = 1, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, n), rng.standard_normal((n, n)) + 3.0 * np.eye(n)


@pytest.mark.parametrize(("n", "m"), [(2, 1), (3, 1), (10, 5), (4, 4)])
def test_from_jacobian_is_the_constructors_state(n, m):
    x, J = _arrays(n, m)
    qdot = np.linspace(-0.1, 0.1, m)
    fast = qr.RenderState.from_jacobian(x, J, m, qdot, 1e-3)
    slow = qr.RenderState(x, J[:, :m], J[:, m:], qdot_a=qdot, dt=1e-3)
    for name in ("x", "J_a", "J_p", "J", "qdot_a"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
    assert (fast.n, fast.m, fast.dt) == (slow.n, slow.m, slow.dt)
    assert fast.rcond == slow.rcond and fast.degenerate == slow.degenerate
    tau = np.linspace(1.0, 2.0, m)
    np.testing.assert_array_equal(fast.rendered_torque(tau), slow.rendered_torque(tau))
    assert fast.J is J  # kept, not re-stacked


@pytest.mark.parametrize("where", ["x", "J", "qdot_a"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_from_jacobian_still_refuses_non_finite_values(where, bad):
    x, J = _arrays()
    qdot = np.zeros(1)
    {"x": x, "J": J, "qdot_a": qdot}[where].flat[-1] = bad
    with pytest.raises(InvalidStateError, match=where):
        qr.RenderState.from_jacobian(x, J, 1, qdot, 1e-3)


def test_from_jacobian_accepts_huge_finite_values():
    x, J = _arrays()
    J[0, 0] = J[1, 1] = 1e308  # a sum would overflow; every entry is finite
    state = qr.RenderState.from_jacobian(x, J, 1)
    assert state.J is J


@pytest.mark.parametrize("case", ["list", "int", "wrong_J", "wrong_qdot", "m_too_big"])
def test_from_jacobian_validates_what_is_not_a_models_output(case):
    x, J = _arrays()
    qdot: object = np.zeros(1)
    m = 1
    if case == "list":
        state = qr.RenderState.from_jacobian(x.tolist(), J.tolist(), 1)  # type: ignore[arg-type]
        np.testing.assert_array_equal(state.J, J)
        return
    if case == "int":
        state = qr.RenderState.from_jacobian(np.arange(3), np.eye(3, dtype=int), 1)
        assert state.x.dtype == np.float64 and state.J.dtype == np.float64
        return
    if case == "wrong_J":
        J = J[:, :2]
    elif case == "wrong_qdot":
        qdot = np.zeros(2)
    else:
        m = 4
    with pytest.raises(InvalidStateError):
        qr.RenderState.from_jacobian(x, J, m, qdot, 1e-3)  # type: ignore[arg-type]


def test_import_qprender_loads_the_core_only() -> None:
    """The rendering core imports no pydantic and no yaml; the device descriptions
    (load_device, ...) are imported when first used; a run configuration is the
    application's (qprender.app.load_config), not a root name."""
    import subprocess
    import sys

    code = ("import sys, qprender as qr; "
            "assert 'pydantic' not in sys.modules and 'yaml' not in sys.modules, 'eager'; "
            "assert 'load_config' not in dir(qr) and 'load_device' in dir(qr); "
            "qr.load_device; assert 'pydantic' in sys.modules; "
            "from qprender import ConfigFileError, DeviceDescription; "
            "from qprender.app import load_config; "
            "print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


@pytest.mark.parametrize(
    ("kwargs", "argument"),
    [
        ({"x": [np.nan, 0.0], "J_a": J_A, "J_p": J_P}, "x"),
        ({"x": [0.0, 0.0], "J_a": [[np.inf], [1.0]], "J_p": J_P}, "J_a"),
        ({"x": [0.0, 0.0], "J_a": J_A, "J_p": [[1.0], [np.nan]]}, "J_p"),
        ({"x": [0.0, 0.0], "J_a": J_A, "J_p": np.zeros((2, 2))}, "J_p"),
        ({"x": [0.0, 0.0, 0.0], "J_a": J_A, "J_p": J_P}, "J_a"),
        ({"x": [0.0, 0.0], "J_a": np.zeros((2, 0)), "J_p": np.eye(2)}, "J_a"),
        ({"x": [0.0, 0.0], "J_a": J_A, "J_p": J_P, "qdot_a": [1.0, 2.0]}, "qdot_a"),
        ({"x": [0.0, 0.0], "J_a": J_A, "J_p": J_P, "qdot_a": [np.nan]}, "qdot_a"),
        ({"x": [0.0, 0.0], "J_a": J_A, "J_p": J_P, "dt": 0.0}, "dt"),
        ({"x": [[0.0, 0.0]], "J_a": J_A, "J_p": J_P}, "x"),
        ({"x": ["a", 0.0], "J_a": J_A, "J_p": J_P}, "x"),
    ],
)
def test_render_state_names_the_bad_argument(kwargs: dict, argument: str) -> None:
    with pytest.raises(qr.InvalidStateError) as err:
        qr.RenderState(**kwargs)
    assert err.value.argument == argument
    assert str(err.value).startswith(argument + ":")
    assert isinstance(err.value, ValueError)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 15), decades=st.integers(0, 12))
def test_rcond_estimate_and_rendered_torque(seed: int, n: int, decades: int) -> None:
    """The LU-based state: rcond (LAPACK gecon, 1-norm) brackets the 2-norm σ_min/σ_max
    (κ₁ is within a factor n of κ₂, and gecon never underestimates rcond₁), and γ_r solves
    Jᵀγ_r = [τ_a; 0] to round-off."""
    rng = np.random.default_rng(seed)
    U, _ = np.linalg.qr(rng.normal(size=(n, n)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    J = U @ np.diag(np.logspace(0, -decades, n)) @ V.T
    m = max(1, n // 3)
    state = qr.RenderState(rng.normal(size=n), J[:, :m], J[:, m:])
    s = np.linalg.svd(J, compute_uv=False)
    rcond2 = s[-1] / s[0]
    assert rcond2 / n * (1 - 1e-9) <= state.rcond <= 10 * n * rcond2
    if not state.degenerate:
        tau = rng.normal(size=m)
        gamma = state.rendered_torque(tau)
        rhs = np.concatenate((tau, np.zeros(n - m)))
        assert np.allclose(J.T @ gamma, rhs, atol=1e-9 * np.abs(J).sum() * np.abs(gamma).max())
