"""qprender.problem: the QP's finiteness check and the row normalisation, against their
clear numpy forms (the oracles)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qprender.plan import RenderPlan
from qprender.problem import (
    QP,
    Equality,
    InequalityRows,
    Objective,
    identity,
    normalized_rows,
    zeros,
)


def _finite_oracle(qp: QP) -> bool:
    data = (qp.P, qp.q, qp.A, qp.b, qp.G)
    return all(np.isfinite(a).all() for a in data) and not (
        np.isnan(qp.lower).any() or np.isnan(qp.upper).any())


SPOILS = [np.nan, np.inf, -np.inf, 1e308]


@settings(max_examples=400, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), d=st.integers(1, 6), p=st.integers(0, 3),
       r=st.integers(0, 4), where=st.sampled_from(["none", "P", "q", "A", "b", "G", "lower",
                                                      "upper"]),
       spoil=st.sampled_from(SPOILS), count=st.integers(1, 3))
def test_is_finite_equals_the_oracle(seed, d, p, r, where, spoil, count) -> None:
    rng = np.random.default_rng(seed)
    arrays = {"P": np.eye(d), "q": rng.normal(size=d), "A": rng.normal(size=(p, d)),
              "b": rng.normal(size=p), "G": rng.normal(size=(r, d)),
              "lower": rng.normal(size=r) - 1.0, "upper": rng.normal(size=r) + 1.0}
    arrays["lower"][rng.random(r) < 0.3] = -np.inf
    arrays["upper"][rng.random(r) < 0.3] = np.inf
    if where != "none" and arrays[where].size:
        flat = arrays[where].reshape(-1)
        flat[rng.integers(0, flat.size, count)] = spoil
    qp = QP(**arrays)
    # the same arrays in a plan's packed buffer, as Renderer.step holds them
    plan = RenderPlan((d, 1, d, p, r), None)
    for name, value in arrays.items():
        getattr(plan.qp, name)[...] = value
    with np.errstate(all="ignore"):  # as inside Renderer.step
        assert qp.is_finite() == _finite_oracle(qp)
        assert plan.qp.packed is not None
        assert plan.qp.is_finite() == _finite_oracle(qp)
        # a QP made from the plan's keeps no packed buffer of arrays it does not hold
        assert dataclasses.replace(plan.qp, q=plan.qp.q.copy()).packed is None


def test_an_infinite_lower_bound_of_the_wrong_sign_is_not_nan() -> None:
    qp = QP(np.eye(1), np.zeros(1), np.zeros((0, 1)), np.zeros(0), np.ones((2, 1)),
            np.array([np.inf, -np.inf]), np.array([np.inf, -np.inf]))
    with np.errstate(all="ignore"):
        assert qp.is_finite() and _finite_oracle(qp)


@pytest.mark.parametrize("rows", [1, 3, 5])
def test_normalized_rows_equal_the_oracle(rows: int) -> None:
    rng = np.random.default_rng(rows)
    A = rng.normal(size=(rows, 6)) * 10.0 ** rng.uniform(-3, 3, (rows, 1))
    b = rng.normal(size=rows)
    got, deficient = normalized_rows(Equality(A, b))
    norms = np.linalg.norm(A, axis=1)
    np.testing.assert_allclose(got.A, A / norms[:, None], rtol=1e-14)
    np.testing.assert_allclose(got.b, b / norms, rtol=1e-14)
    assert not deficient
    A[0] = 0.0
    got, deficient = normalized_rows(Equality(A, b))
    assert deficient and not got.A[0].any() and got.b[0] == b[0]


def _normalized_oracle(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """The numpy form: rows over their norms, a row at most 1e-300 + 1e-14 of the largest
    norm (every row when that is 0) kept as it is."""
    norms = np.sqrt(np.einsum("ij,ij->i", A, A))
    scale = float(norms.max())
    zero = norms <= 1e-300 + 1e-14 * scale if scale > 0 else np.ones_like(norms, dtype=bool)
    safe = np.where(zero, 1.0, norms)
    return A / safe[:, None], b / safe, bool(zero.any())


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), p=st.integers(1, 6), d=st.integers(1, 10),
       vanish=st.sampled_from(["none", "one", "all", "tiny"]))
def test_normalized_rows_and_the_plan_equal_the_oracle(seed: int, p: int, d: int,
                                                       vanish: str) -> None:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(p, d)) * 10.0 ** rng.uniform(-100, 100, (p, 1))
    b = rng.normal(size=p)
    if vanish == "one":
        A[rng.integers(p)] = 0.0
    elif vanish == "all":
        A[:] = 0.0
    elif vanish == "tiny" and p > 1:
        A[0] = A[1] * 1e-15
    want_A, want_b, want_deficient = _normalized_oracle(A, b)
    got, deficient = normalized_rows(Equality(A, b))
    plan = RenderPlan((d, 1, d, p, 0), None)
    plan_deficient = plan.load(Objective(np.eye(d), np.zeros(d)), Equality(A, b),
                               InequalityRows.empty(d))
    for A_, b_ in ((got.A, got.b), (plan.qp.A, plan.qp.b)):
        np.testing.assert_allclose(A_, want_A, rtol=1e-14, atol=0.0)
        np.testing.assert_allclose(b_, want_b, rtol=1e-14, atol=0.0)
    assert deficient == plan_deficient == want_deficient


def test_constant_blocks_are_shared_and_read_only() -> None:
    """identity(n) and zeros(k) are made once and cannot be written through (a strategy's
    terms hand them out every step; the renderer copies them into its plan)."""
    assert identity(3) is identity(3) and zeros(2) is zeros(2)
    np.testing.assert_array_equal(identity(3), np.eye(3))
    np.testing.assert_array_equal(zeros(2), np.zeros(2))
    for constant in (identity(3), zeros(2)):
        with pytest.raises(ValueError, match="read-only"):
            constant[0] = 1.0
