"""The compiled kernels (qprender.kernels.compiled): ready before the first control period and
never compiled inside one; the transposed LU solve equals LAPACK's. The other kernels are
checked against their numpy oracles with the modules that call them (test_guard.py,
test_linalg.py, test_projection.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr

from .generators import STRATEGIES, make_case, strategy_for


def test_the_kernels_are_compiled_before_a_step_and_never_in_one() -> None:
    """The compiled kernels (qprender.kernels) are ready before the first control period,
    for read-only float64 arrays of any layout, and a renderer's steps (every strategy,
    with and without rows, closed form and daqp) compile nothing."""
    from qprender.kernels import compiled as kernels


    compiled = (kernels._max_row_violation, kernels._all_finite, kernels._one_column,
                kernels._lu_solve_transposed, kernels._normalize_rows, kernels._kkt_solution,
                kernels._reduced, kernels._intervals, kernels._clip)
    before = [list(k.signatures) for k in compiled]
    assert all(before)
    for name in STRATEGIES:
        for n, m, rows in ((4, 2, []), (4, 2, [qr.ActuatorSaturation(0.05)]),
                           (3, 1, [qr.ActuatorSaturation(0.05)])):
            case = make_case(7, n, m)
            for solver in ("closed-form", "daqp"):
                if solver == "closed-form" and rows and m > 1:
                    continue  # the rows couple two actuators: a QP solver's problem
                renderer = qr.Renderer(strategy_for(name, case), rows, solver=solver)
                assert renderer.step(case.state, case.x_d).status.is_solver_answer
    assert [list(k.signatures) for k in compiled] == before
    with pytest.raises(TypeError):  # another type is refused, not compiled
        kernels._clip(np.zeros(1, dtype=np.int64), np.zeros(1), np.ones(1), 1e-12)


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
