"""RenderState: the validating constructor and the control loop's trusted one."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr
from qprender.errors import InvalidStateError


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


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12), data=st.data())
def test_the_compiled_transposed_lu_solve_equals_lapacks(seed: int, n: int, data) -> None:
    """kernels.lu_solve_transposed against LAPACK's getrs (trans=1) on the same factors."""
    from scipy.linalg import lapack

    from qprender.kernels import compiled

    m = data.draw(st.integers(1, n))
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) * 10.0 ** rng.uniform(-3, 3, (1, n)) + 0.1 * np.eye(n)
    lu, piv, info = lapack.dgetrf(A)
    assert info == 0
    tau = rng.normal(size=m)
    rhs = np.zeros(n)
    rhs[:m] = tau
    want = lapack.dgetrs(lu, piv, rhs, trans=1)[0]
    got = compiled.lu_solve_transposed(lu, piv, tau)
    scale = float(np.abs(np.linalg.solve(A.T, rhs)).max())
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15 * np.linalg.cond(A) * scale)
    np.testing.assert_allclose(A.T @ got, rhs, atol=1e-9 * (1 + np.abs(A).max() * scale))
