"""The actuator reduction against its clear forms (the oracles): the reduction itself
against its numpy expressions, and its per-row bookkeeping (separability, the per-actuator
intervals, the clip) against the row-by-row form, on random rows of every kind (one
actuator, several, none, zero coefficients, infinite bounds)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from qprender import kernels
from qprender.problem import QP, AffineMap, ClosedForm, RenderProblem
from qprender.projection import (
    INTERVAL_TOL,
    SEPARABLE_RTOL,
    ActuatorReduction,
    reduce_to_actuators,
)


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


# --- the reduction itself against its numpy form (the oracle) ------------------------------

def reduction_oracle(problem: RenderProblem, z0: np.ndarray) -> ActuatorReduction:
    """reduce_to_actuators as numpy expressions: the KKT system [[P, Cᵀ], [C, 0]] W' =
    [0; 0; I] with C = [A; M], solved by LAPACK (least squares when singular)."""
    qp = problem.qp
    M, c = problem.actuator_map
    d, m, p = qp.d, M.shape[0], qp.A.shape[0]
    C = np.vstack((qp.A, M))
    kkt = np.block([[qp.P, C.T], [C, np.zeros((p + m, p + m))]])
    rhs = np.vstack((np.zeros((d + p, m)), np.eye(m)))
    try:
        W = np.linalg.solve(kkt, rhs)[:d]
    except np.linalg.LinAlgError:
        W = np.linalg.lstsq(kkt, rhs, rcond=None)[0][:d]
    tau0 = M @ z0 + c
    offset = qp.G @ (z0 - W @ tau0)
    return ActuatorReduction(z0=z0, tau0=tau0, W=W, hessian=W.T @ qp.P @ W, R=qp.G @ W,
                             lower=qp.lower - offset, upper=qp.upper - offset,
                             exact_map=bool(np.all(np.abs(M @ W - np.eye(m)) <= 1e-9)))


@st.composite
def problems(draw: st.DrawFn) -> tuple[RenderProblem, np.ndarray]:
    """A rendering problem's shape: d variables, p ≤ d − m equality rows, m actuators, r
    rows; P positive definite, or singular in the directions the rows do not pin."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    m = draw(st.integers(1, 4))
    d = draw(st.integers(m, 8))
    p = draw(st.integers(0, d - m))
    r = draw(st.integers(0, 6))
    B = rng.normal(size=(d, d))
    P = B @ B.T + 0.1 * np.eye(d) if draw(st.booleans()) else np.eye(d)
    A = rng.normal(size=(p, d)) * 10.0 ** rng.uniform(-2, 2, (p, 1))
    M = rng.normal(size=(m, d)) * 10.0 ** rng.uniform(-1, 2)
    G = rng.normal(size=(r, d))
    lower = rng.normal(size=r) - 1.0
    upper = lower + rng.uniform(0.0, 3.0, r)
    lower[rng.random(r) < 0.2] = -np.inf
    upper[rng.random(r) < 0.2] = np.inf
    qp = QP(P, rng.normal(size=d), A, rng.normal(size=p), G, lower, upper)
    amap = AffineMap(M, rng.normal(size=m))
    problem = RenderProblem(qp=qp, actuator_map=amap, pose_map=None, gamma_d=np.zeros(d),
                            closed_form=lambda: ClosedForm(np.zeros(d)))
    return problem, rng.normal(size=d) * 10.0 ** rng.uniform(-2, 2)


def _close(got: np.ndarray, want: np.ndarray, scale: float, rtol: float) -> None:
    """Equal to ``rtol`` relative, or to ``rtol`` of the operands' scale where a difference
    of large terms cancels (a bound less its offset)."""
    np.testing.assert_allclose(got, want, rtol=rtol, atol=rtol * scale)


def _solve_rtol(problem: RenderProblem) -> float:
    """1e-12, or the forward-error bound of two backward-stable solves of the KKT system
    (LAPACK's and the kernel's), 1e-15 × its condition number, when that is larger."""
    qp, M = problem.qp, problem.actuator_map.M
    C = np.vstack((qp.A, M))
    k = C.shape[0]
    kkt = np.block([[qp.P, C.T], [C, np.zeros((k, k))]])
    return max(1e-12, 1e-15 * float(np.linalg.cond(kkt)))


@settings(max_examples=300, deadline=None)
@given(problems())
def test_the_reduction_equals_the_numpy_oracle(case: tuple[RenderProblem, np.ndarray]) -> None:
    problem, z0 = case
    got = reduce_to_actuators(problem, ClosedForm(z0))
    want = reduction_oracle(problem, z0)
    # the scale of the operands: ‖W‖ ‖M‖ for W, the terms of the products elsewhere
    w_scale = float(np.max(np.abs(want.W), initial=1.0))
    tau_scale = float(np.abs(problem.actuator_map.M).sum(axis=1).max()
                      * np.abs(z0).max(initial=0.0) + np.abs(problem.actuator_map.c).max())
    g = np.abs(problem.qp.G).sum(axis=1).max(initial=0.0)
    offset_scale = g * (np.abs(z0).max(initial=0.0) + w_scale * tau_scale)
    rtol = _solve_rtol(problem)
    _close(got.W, want.W, w_scale, rtol)
    _close(got.tau0, want.tau0, tau_scale, 1e-12)  # no solve: M z₀ + c
    _close(got.hessian, want.hessian, w_scale**2 * float(np.abs(problem.qp.P).max()), rtol)
    _close(got.R, want.R, g * w_scale, rtol)
    finite_lo, finite_up = np.isfinite(want.lower), np.isfinite(want.upper)
    np.testing.assert_array_equal(np.isfinite(got.lower), finite_lo)
    np.testing.assert_array_equal(np.isfinite(got.upper), finite_up)
    _close(got.lower[finite_lo], want.lower[finite_lo], offset_scale + 1.0, rtol)
    _close(got.upper[finite_up], want.upper[finite_up], offset_scale + 1.0, rtol)
    assert got.exact_map == want.exact_map


def test_a_singular_kkt_matrix_takes_the_least_squares_route() -> None:
    """Two equal actuator rows: the KKT matrix is singular, the kernel says so, and the
    reduction is the minimum-norm one (M W ≠ I: not every command is reachable)."""
    d = 3
    qp = QP(np.eye(d), np.zeros(d), np.zeros((0, d)), np.zeros(0), np.eye(d)[:1],
            np.array([-1.0]), np.array([1.0]))
    M = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert kernels.kkt_solution(qp.P, qp.A, M) is None
    problem = RenderProblem(qp=qp, actuator_map=AffineMap(M, np.zeros(2)), pose_map=None,
                            gamma_d=np.zeros(d), closed_form=lambda: ClosedForm(np.ones(d)))
    got = reduce_to_actuators(problem, ClosedForm(np.ones(d)))
    want = reduction_oracle(problem, np.ones(d))
    np.testing.assert_allclose(got.W, want.W, rtol=1e-12, atol=1e-14)
    for field in ("tau0", "hessian", "R", "lower", "upper"):
        np.testing.assert_allclose(getattr(got, field), getattr(want, field), rtol=1e-12,
                                   atol=1e-14, err_msg=field)
    assert not got.exact_map and not want.exact_map
