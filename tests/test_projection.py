"""The actuator reduction's per-row bookkeeping against its clear, row-by-row form (the
oracle): separability and the per-actuator intervals, on random rows of every kind (one
actuator, several, none, zero coefficients, infinite bounds)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from qprender.projection import INTERVAL_TOL, SEPARABLE_RTOL, ActuatorReduction


def separable_oracle(r: ActuatorReduction) -> bool:
    m = r.tau0.shape[0]
    if not r.exact_map:
        return False
    if m == 1:
        return True
    H = r.hessian
    scale = float(np.max(np.abs(np.diag(H)))) or 1.0
    off = H - np.diag(np.diag(H))
    if np.max(np.abs(off)) > SEPARABLE_RTOL * scale:
        return False
    for row in r.R:
        big = np.abs(row) > SEPARABLE_RTOL * max(float(np.max(np.abs(row))), 1e-300)
        if np.count_nonzero(big) > 1:
            return False
    return True


def intervals_oracle(r: ActuatorReduction) -> tuple[np.ndarray, np.ndarray, bool]:
    m = r.tau0.shape[0]
    lo, hi = np.full(m, -np.inf), np.full(m, np.inf)
    consistent = True
    for row, lb, ub in zip(r.R, r.lower, r.upper, strict=True):
        peak = float(np.max(np.abs(row))) if row.size else 0.0
        support = np.flatnonzero(np.abs(row) > SEPARABLE_RTOL * max(peak, 1e-300))
        if peak == 0.0 or support.size == 0:
            tol = INTERVAL_TOL * max(1.0, abs(lb) if np.isfinite(lb) else 1.0,
                                     abs(ub) if np.isfinite(ub) else 1.0)
            consistent &= bool(lb <= tol and ub >= -tol)
            continue
        if support.size > 1:
            continue
        j = int(support[0])
        a = row[j]
        b1, b2 = (lb / a, ub / a) if a > 0 else (ub / a, lb / a)
        lo[j], hi[j] = max(lo[j], b1), min(hi[j], b2)
    return lo, hi, consistent


@st.composite
def reductions(draw: st.DrawFn) -> ActuatorReduction:
    m = draw(st.integers(1, 5))
    rows = draw(st.integers(0, 8))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    R = rng.normal(size=(rows, m))
    for i in range(rows):  # one actuator, several, or none
        kind = rng.integers(0, 3)
        if kind == 0:
            keep = rng.integers(0, m)
            R[i, np.arange(m) != keep] = 0.0
        elif kind == 1 and rng.random() < 0.3:
            R[i] = 0.0
    lower = rng.normal(size=rows) - 1.0
    upper = lower + rng.uniform(0.0, 3.0, rows)
    lower[rng.random(rows) < 0.2] = -np.inf
    upper[rng.random(rows) < 0.2] = np.inf
    diag = rng.uniform(0.1, 2.0, m)
    H = np.diag(diag)
    if rng.random() < 0.3 and m > 1:
        H[0, 1] = H[1, 0] = 0.1
    return ActuatorReduction(z0=np.zeros(m), tau0=rng.normal(size=m) * 3.0, W=np.eye(m),
                             hessian=H, R=R, lower=lower, upper=upper,
                             exact_map=bool(rng.random() < 0.9))


@settings(max_examples=300)
@given(reductions())
def test_separable_and_intervals_match_the_row_by_row_oracle(r: ActuatorReduction) -> None:
    assert r.separable == separable_oracle(r)
    lo, hi, ok = r.intervals()
    lo2, hi2, ok2 = intervals_oracle(r)
    np.testing.assert_allclose(lo, lo2, rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(hi, hi2, rtol=1e-12, atol=0.0)
    assert ok == ok2


def clip_oracle(r: ActuatorReduction) -> np.ndarray | None:
    lo, hi, consistent = intervals_oracle(r)
    if not consistent or np.any(lo > hi + INTERVAL_TOL * np.maximum(1.0, np.abs(hi))):
        return None
    return np.minimum(np.maximum(r.tau0, lo), np.maximum(lo, hi))


@settings(max_examples=300)
@given(reductions(), st.sampled_from([None, np.nan, np.inf, -np.inf]))
def test_clip_matches_the_numpy_oracle(r: ActuatorReduction, spoil: float | None) -> None:
    if spoil is not None:  # a non-finite closed form must stay visible, never be clipped away
        r.tau0[0] = spoil
    got, want = r.clip(), clip_oracle(r)
    assert (got is None) == (want is None)
    if got is not None:
        np.testing.assert_array_equal(got, want)
