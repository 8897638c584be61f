"""qprender.linalg.lstsq against its oracle, numpy.linalg.lstsq (the same LAPACK routine
behind a slower wrapper): solution to 1e-12 relative and the same rank."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qprender.linalg import clip, lstsq


def _oracle(a: np.ndarray, b: np.ndarray, rcond: float | None) -> tuple[np.ndarray, int]:
    x, _, rank, _ = np.linalg.lstsq(a, b, rcond=rcond)
    return x, int(rank)


def _matrix(seed: int, rows: int, cols: int, rank: int, spread: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    k = min(rank, rows, cols)
    U = np.linalg.qr(rng.standard_normal((rows, rows)))[0][:, :k]
    V = np.linalg.qr(rng.standard_normal((cols, cols)))[0][:, :k]
    s = np.geomspace(1.0, spread, k) if k else np.zeros(0)
    return (U * s) @ V.T


@settings(max_examples=400, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 20), cols=st.integers(1, 20),
       deficiency=st.integers(0, 3), spread=st.sampled_from([1.0, 1e-3, 1e-8, 1e-12]),
       nrhs=st.sampled_from([0, 1, 3]), rcond=st.sampled_from([None, 1e-10, 1e-13]))
def test_matches_numpy(seed, rows, cols, deficiency, spread, nrhs, rcond):
    a = _matrix(seed, rows, cols, max(min(rows, cols) - deficiency, 0), spread)
    rng = np.random.default_rng(seed + 1)
    b = rng.standard_normal(rows) if nrhs == 0 else rng.standard_normal((rows, nrhs))
    x, rank = lstsq(a, b, rcond)
    x_ref, rank_ref = _oracle(a, b, rcond)
    assert x.shape == x_ref.shape
    assert rank == rank_ref
    scale = max(float(np.abs(x_ref).max(initial=0.0)), 1.0)
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-12 * scale)


def test_the_solution_is_a_fresh_contiguous_array():
    a = np.array([[1.0], [2.0]])
    b = np.array([1.0, 2.0])
    x, rank = lstsq(a, b)
    assert rank == 1 and x.flags.c_contiguous and x.shape == (1,)
    x[0] = 7.0
    assert b.tolist() == [1.0, 2.0] and a.tolist() == [[1.0], [2.0]]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input_gives_nan_and_rank_zero(bad):
    a = np.eye(3)
    a[1, 2] = bad
    x, rank = lstsq(a, np.ones(3))
    assert rank == 0 and np.isnan(x).all()
    x, rank = lstsq(np.eye(3), np.array([1.0, bad, 0.0]))
    assert rank == 0 and np.isnan(x).all()


def test_empty_systems():
    x, rank = lstsq(np.zeros((3, 0)), np.ones(3))
    assert x.shape == (0,) and rank == 0
    x, rank = lstsq(np.zeros((0, 2)), np.zeros(0))
    assert x.tolist() == [0.0, 0.0] and rank == 0


@settings(max_examples=400, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 20),
       magnitude=st.sampled_from([1e-150, 1e-8, 1.0, 1e8, 1e150]),
       zero=st.booleans(), rcond=st.sampled_from([None, 1e-10, 0.5, 1.0, 2.0]))
def test_one_column_matches_numpy(seed, rows, magnitude, zero, rcond):
    """The one-column form (no SVD) against numpy's gelsd, over 300 orders of magnitude."""
    rng = np.random.default_rng(seed)
    a = np.zeros((rows, 1)) if zero else magnitude * rng.standard_normal((rows, 1))
    b = rng.standard_normal(rows)
    x, rank = lstsq(a, b, rcond)
    x_ref, rank_ref = _oracle(a, b, rcond)
    assert x.shape == x_ref.shape == (1,)
    assert rank == rank_ref
    np.testing.assert_allclose(x, x_ref, rtol=1e-12, atol=0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_one_column_non_finite_gives_nan_and_rank_zero(bad):
    x, rank = lstsq(np.array([[1.0], [bad]]), np.ones(2))
    assert rank == 0 and np.isnan(x).all()
    x, rank = lstsq(np.array([[1.0], [2.0]]), np.array([bad, 0.0]))
    assert rank == 0 and np.isnan(x).all()


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=500, deadline=None)
@given(a=st.lists(finite_or_not, min_size=1, max_size=6), data=st.data())
def test_clip_equals_numpy_clip_bit_for_bit(a, data):
    """NaN in the value or a bound, infinite bounds, crossed bounds, scalar bounds."""
    x = np.array(a)
    lo = np.array(data.draw(st.lists(finite_or_not, min_size=len(a), max_size=len(a))))
    hi = np.array(data.draw(st.lists(finite_or_not, min_size=len(a), max_size=len(a))))
    for bounds in ((lo, hi), (float(lo[0]), float(hi[0])), (0.0, hi)):
        got, ref = clip(x, *bounds), np.clip(x, *bounds)
        assert got.shape == ref.shape
        assert got.tobytes() == ref.tobytes(), (x, bounds, got, ref)
    got, ref = clip(0.0, lo, hi), np.clip(0.0, lo, hi)
    assert got.tobytes() == ref.tobytes()
