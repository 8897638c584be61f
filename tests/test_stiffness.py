"""User-stiffness estimators and their regularisation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qprender as qr
from qprender.sim import Simulator
from qprender.stiffness import (
    DifferenceQuotient,
    RecursiveLeastSquares,
    Regularizer,
    StiffnessLimits,
)

from .helpers import FINGER_CONFIGS, FINGER_FILE, command

LIMITS = StiffnessLimits(margin=0.005, k_min=0.005, k_max=1.0)
K_TRUE = np.array([[0.045, 0.008], [0.008, 0.035]])


def exciting(t: float) -> np.ndarray:
    """A persistently exciting 2-D motion: two incommensurate sinusoids."""
    return np.array([0.4 + 0.2 * np.sin(2 * np.pi * 0.3 * t),
                     0.5 + 0.2 * np.sin(2 * np.pi * 0.47 * t + 1.0)])


def test_rls_recovers_a_known_stiffness_to_5_percent() -> None:
    rng = np.random.default_rng(0)
    b = np.array([-0.01, 0.005])
    est = RecursiveLeastSquares(np.eye(2) * 0.04, regularizer=Regularizer(LIMITS))
    for i in range(20000):
        x = exciting(i * 1e-3)
        est.update(x, K_TRUE @ x + b + rng.normal(0.0, 1e-4, 2))
    assert np.abs(est.current() - K_TRUE).max() <= 0.05 * np.abs(K_TRUE).max()


def test_rls_converges_to_the_simulated_fingers_stiffness() -> None:
    """The simulated user moves the finger along a 2-D referent (no device force); the
    external torque on the finger against its pose gives back K_f to 5 %. No forgetting, 24 s
    (over 7 cycles), so that the damping term, in quadrature with x, averages out."""
    device = qr.load_device(FINGER_FILE)

    def user(t: float, x: np.ndarray) -> np.ndarray:
        return 0.3 * (exciting(t) * 0.7 - x)

    sim = Simulator(device, user=user, seed=0, x_init=np.radians([15.0, 20.0]))
    est = RecursiveLeastSquares(np.eye(2) * 0.1, forgetting=1.0,
                                regularizer=Regularizer(LIMITS))
    for _ in range(24000):
        sim.write(command("force", [0.0]))
        truth = sim.truth()
        est.update(truth.x, truth.gamma_user + truth.gamma_dev)
    K_f = np.diag(sim.finger.stiffness)
    assert np.abs(est.current() - K_f).max() <= 0.05 * np.abs(K_f).max()


def test_rls_holds_when_the_motion_is_one_dimensional() -> None:
    est = RecursiveLeastSquares(np.eye(2) * 0.04, regularizer=Regularizer(LIMITS))
    start = est.current()
    direction = np.array([1.0, 0.6]) / np.hypot(1.0, 0.6)
    for i in range(5000):
        x = 0.4 + 0.3 * np.sin(i * 2e-3) * direction
        est.update(x, K_TRUE @ x)
    np.testing.assert_array_equal(est.current(), start)
    assert est.held > 0 and est.excitation < est.min_excitation
    report = est.identification()  # and it says so
    assert report["identified"] == 0.0 and report["accepted"] == 0.0 and not est.identified
    assert report["samples"] == 5000 and 0.0 <= report["excitation"] < 1.0


def test_the_identification_report_counts_updates_and_excitation() -> None:
    est = RecursiveLeastSquares(np.eye(2) * 0.04, regularizer=Regularizer(LIMITS))
    for i in range(3000):
        x = exciting(i * 1e-3)
        est.update(x, K_TRUE @ x)
    est.update([np.nan, 0.0], [0.0, 0.0])  # held, not a sample
    report = est.identification()
    assert est.identified and report["identified"] == 1.0
    assert report["samples"] == 3000 and 0 < report["accepted"] <= 3000
    assert report["accepted"] + report["held"] <= report["samples"] + 1
    assert report["excitation"] == pytest.approx(est.peak_excitation / est.min_excitation)
    assert report["excitation"] >= 1.0
    dq = DifferenceQuotient(np.eye(2) * 0.04, regularizer=Regularizer(LIMITS))
    for i in range(200):
        x = exciting(i * 0.05)
        dq.update(x, K_TRUE @ x)
    dq_report = dq.identification()
    assert dq_report["identified"] == 1.0 and np.isnan(dq_report["excitation"])


def test_a_run_that_never_identifies_its_estimate_says_so(tmp_path: Path) -> None:
    """Tracking with RLS: the relaxed finger moves along one direction, so the estimate
    never leaves its prior; the run summary and a warning say so."""
    from typer.testing import CliRunner

    from qprender.app.cli import app

    configs = FINGER_CONFIGS
    text = (configs / "tracking-operational-space.yaml").read_text().replace(
        "    kind: fixed\n    matrix: [[0.04, 0.0], [0.0, 0.04]]",
        "    kind: rls\n    initial: [[0.04, 0.0], [0.0, 0.04]]").replace(
        "description: ../device.yaml", f"description: {configs.parent / 'device.yaml'}")
    assert "kind: rls" in text
    path = tmp_path / "rls.yaml"
    path.write_text(text)
    result = CliRunner().invoke(app, ["run", str(path), "--no-log", "--duration", "1"])
    assert result.exit_code == 0, result.output
    flat = " ".join(result.output.replace("│", " ").split())
    assert "K_st estimate NOT identified, prior used, excitation" in flat, flat
    assert "never left its initial value" in flat and "min_excitation_deg2" in flat


def test_the_identification_line() -> None:
    from qprender.app.cli.run import describe_identification

    assert describe_identification({"identified": 1.0, "accepted": 804.0, "samples": 3000.0,
                                    "held": 2.0, "excitation": 6.04}) == (
        "identified: 804/3000 updates, excitation 6×")
    assert describe_identification({"identified": 0.0, "accepted": 0.0, "samples": 9.0,
                                    "held": 9.0, "excitation": float("nan")}) == (
        "NOT identified, prior used")


def eigenvalue_clamp(limits: StiffnessLimits, K_raw: np.ndarray) -> np.ndarray:
    """The regularisation in closed form, an oracle for the QP where its rows are
    inactive: symmetrise and clamp the eigenvalues to [margin, k_max] (NaN counts as 0,
    entries beyond 10³·k_max are clipped first)."""
    big = 1e3 * limits.k_max
    K = np.clip(np.nan_to_num(np.asarray(K_raw, dtype=np.float64), nan=0.0), -big, big)
    w, V = np.linalg.eigh(0.5 * (K + K.T))
    out = (V * np.clip(w, limits.margin, limits.k_max)) @ V.T
    return np.asarray(0.5 * (out + out.T))


@settings(max_examples=300)
@given(raw=st.lists(st.one_of(st.floats(-10.0, 10.0),
                              st.sampled_from([np.nan, np.inf, -np.inf, 0.0])),
                    min_size=4, max_size=4),
       step=st.sampled_from([None, 0.01]))
def test_regularised_estimate_is_always_symmetric_with_eigenvalues_in_bounds(
        raw: list[float], step: float | None) -> None:
    limits = StiffnessLimits(margin=0.005, k_min=0.005, k_max=1.0, max_step=step)
    est = DifferenceQuotient(np.eye(2) * 0.04, min_dx=0.0, regularizer=Regularizer(limits))
    K_raw = np.array(raw).reshape(2, 2)
    x0 = np.array([0.1, 0.2])
    est.update(x0, np.zeros(2))
    with np.errstate(invalid="ignore"):  # inf·0 in the test's own data
        gamma = K_raw @ np.full(2, 0.01)  # Δγ/Δx per joint from K_raw
    est.update(x0 + 0.01, gamma)
    for K in (est.current(), eigenvalue_clamp(limits, np.nan_to_num(K_raw))):
        assert np.array_equal(K, K.T)
        eig = np.linalg.eigvalsh(K)
        assert eig[0] >= limits.margin * (1 - 1e-6) and eig[-1] <= 2 * limits.k_max


def test_zero_motion_and_nan_hold_the_estimate() -> None:
    for est in (DifferenceQuotient(np.eye(2) * 0.04), RecursiveLeastSquares(np.eye(2) * 0.04)):
        start = est.current()
        for _ in range(100):
            est.update([0.3, 0.3], [0.01, 0.02])  # no motion
        est.update([np.nan, 0.3], [0.0, 0.0])
        est.update([0.4, 0.3], [np.inf, 0.0])
        np.testing.assert_array_equal(est.current(), start)


def test_difference_quotient_ignores_steps_below_the_guard() -> None:
    est = DifferenceQuotient(np.eye(2) * 0.04, min_dx=np.radians(1.0))
    est.update([0.3, 0.3], [0.0, 0.0])
    est.update([0.3 + np.radians(0.1), 0.3], [1.0, 0.0])  # would give 573 N·m/rad
    np.testing.assert_array_equal(est.current(), np.eye(2) * 0.04)
    est.update([0.3 + np.radians(2.0), 0.3], [0.05 * np.radians(2.0), 0.0])
    assert est.current()[0, 0] == pytest.approx(0.05, rel=1e-6)


@settings(max_examples=200)
@given(seed=st.integers(0, 2**32 - 1))
def test_qp_and_fast_path_agree_where_the_rows_are_inactive(seed: int) -> None:
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.05, 0.5, 3)
    K = np.diag(d)
    off = rng.uniform(-1, 1, 3) * d.min() * 0.3
    K[0, 1] = K[1, 0] = off[0]
    K[0, 2] = K[2, 0] = off[1]
    K[1, 2] = K[2, 1] = off[2]  # symmetric, diagonally dominant with margin, in bounds
    r = Regularizer(StiffnessLimits(margin=0.005, k_min=0.005, k_max=1.0))
    np.testing.assert_allclose(r.regularize(K), K, atol=1e-9)
    np.testing.assert_allclose(eigenvalue_clamp(r.limits, K), K, atol=1e-12)


def test_rate_limit_and_blend() -> None:
    r = Regularizer(StiffnessLimits(max_step=0.001))
    prev = np.eye(2) * 0.04
    K = r.regularize(np.eye(2) * 0.5, prev)
    assert K is not None
    assert np.abs(K - prev).max() <= 0.001 + 1e-9
    target = np.eye(2) * 0.2
    blended = Regularizer(StiffnessLimits(blend=0.5, target=target)).regularize(np.eye(2) * 0.1)
    np.testing.assert_allclose(blended, np.eye(2) * 0.15, atol=1e-9)


class Constant:
    """An estimator that reports a constant K_st (``current`` only: nothing to learn)."""

    def current(self) -> np.ndarray:
        return K_TRUE.copy()


def test_operational_space_takes_an_estimator() -> None:
    est = Constant()
    state = qr.RenderState([0.1, 0.2], [[60.0], [-10.0]], [[1.8], [-10.0]])
    a = qr.render(state, [0.4, 0.5], qr.OperationalSpace(0.5, est))
    b = qr.render(state, [0.4, 0.5], qr.OperationalSpace(0.5, K_TRUE))
    np.testing.assert_array_equal(a.tau_a, b.tau_a)
    rls = RecursiveLeastSquares(K_TRUE)
    assert qr.render(state, [0.4, 0.5], qr.OperationalSpace(0.5, rls)).status is qr.Status.OK


@pytest.mark.parametrize("bad", [dict(margin=0.0), dict(k_min=2.0), dict(blend=0.5),
                                 dict(max_step=-1.0)])
def test_bad_limits_are_rejected(bad: dict) -> None:
    with pytest.raises(qr.ConfigurationError):
        StiffnessLimits(**bad)


class _NumpyRls:
    """The numpy form of one RLS update (what RecursiveLeastSquares.update computed before
    the kernel): the oracle of qprender.kernels.estimators.rls_rows."""

    def __init__(self, K0: np.ndarray, forgetting: float, window: int, min_dx: float) -> None:
        n = K0.shape[0]
        self.lam, self.w, self.min_dx = forgetting, 1.0 - 1.0 / max(window, 2), min_dx
        self.theta = np.vstack((K0.T, np.zeros((1, n))))
        self.P = np.eye(n + 1) * 1e3
        self.mean: np.ndarray | None = None
        self.cov = np.zeros((n, n))
        self.last: np.ndarray | None = None
        self.peak = 0.0

    def update(self, x: np.ndarray, g: np.ndarray) -> str:
        if not (np.isfinite(x).all() and np.isfinite(g).all()):
            return "not_finite"
        if self.last is not None and np.max(np.abs(x - self.last)) < self.min_dx:
            return "skipped"
        self.last = x
        if self.mean is None:
            self.mean = x.copy()
        self.mean = self.w * self.mean + (1 - self.w) * x
        dev = x - self.mean
        self.cov = self.w * self.cov + (1 - self.w) * np.outer(dev, dev)
        phi = np.append(x, 1.0)
        Pphi = self.P @ phi
        gain = Pphi / (self.lam + phi @ Pphi)
        self.theta += np.outer(gain, g - phi @ self.theta)
        self.P = (self.P - np.outer(gain, Pphi)) / self.lam
        self.P = 0.5 * (self.P + self.P.T)
        self.peak = max(self.peak, float(np.linalg.eigvalsh(self.cov)[0]))
        return "taken"


@settings(max_examples=40, deadline=None)
@given(n=st.sampled_from([2, 4]), seed=st.integers(0, 10_000),
       forgetting=st.floats(0.9, 1.0), steps=st.integers(1, 60))
def test_the_compiled_rls_update_is_the_numpy_one(n: int, seed: int, forgetting: float,
                                                  steps: int) -> None:
    """Every field of the compiled update (θ, P, the pose mean and covariance, the peak
    excitation, which samples it takes) against the numpy form, to 1e-12 relative, on
    random poses with repeats (skipped samples) and NaN (held ones)."""
    from qprender.kernels.estimators import NOT_FINITE, SKIPPED
    from qprender.stiffness import RecursiveLeastSquares

    rng = np.random.default_rng(seed)
    K0 = np.eye(n) * 0.04
    est = RecursiveLeastSquares(K0, forgetting=forgetting, excitation_window=50)
    oracle = _NumpyRls(est._rows.theta[0, :n].T.copy(), forgetting, 50, est.min_dx)
    x = rng.uniform(0.1, 0.8, n)
    for _ in range(steps):
        kind = rng.integers(0, 10)
        if kind == 0:
            x_s = np.full(n, np.nan)
        elif kind == 1:
            x_s = x + 1e-6  # below min_dx: skipped
        else:
            x = rng.uniform(0.1, 0.8, n)
            x_s = x
        g = rng.normal(0.0, 0.05, n)
        want = oracle.update(x_s, g)
        rows = est._rows
        rows.x[0], rows.gamma[0] = x_s, g
        rows.update()
        got = {NOT_FINITE: "not_finite", SKIPPED: "skipped"}.get(int(rows.status[0]), "taken")
        assert got == want
        for name, value in (("theta", oracle.theta), ("P", oracle.P), ("cov", oracle.cov)):
            assert np.allclose(getattr(rows, name)[0], value, rtol=1e-12,
                               atol=1e-12 * max(1.0, float(np.abs(value).max()))), name
        assert np.isclose(rows.peak[0], oracle.peak, rtol=1e-9, atol=1e-15)


def _qp_oracle(lim: object, K_raw: np.ndarray, K_prev: np.ndarray | None) -> tuple[
        np.ndarray, ...]:
    """The regularisation QP written row by row each call (the form Regularizer.qp had
    before it kept the rows per n): its oracle."""
    n = K_raw.shape[0]
    iu = np.triu_indices(n, 1)
    p = len(iu[0])
    d = n + 2 * p
    S = 0.5 * (K_raw + K_raw.T)
    w = 1.0 - lim.blend  # type: ignore[attr-defined]
    T = lim.target if lim.target is not None else S  # type: ignore[attr-defined]
    goal = w * S + (1.0 - w) * T
    P = np.diag(np.concatenate((np.ones(n), 2.0 * np.ones(p), 1e-9 * np.ones(p))))
    q = np.concatenate((-P[: n + p, : n + p] @ np.concatenate((np.diag(goal), goal[iu])),
                        np.zeros(p)))
    rows, lower, upper = [], [], []
    pair = {(int(i), int(j)): k for k, (i, j) in enumerate(zip(*iu, strict=True))}
    for i in range(n):
        r = np.zeros(d)
        r[i] = 1.0
        for j in range(n):
            if j != i:
                r[n + p + pair[(min(i, j), max(i, j))]] = -1.0
        rows.append(r)
        lower.append(lim.margin)  # type: ignore[attr-defined]
        upper.append(np.inf)
    for k in range(p):
        for sign in (1.0, -1.0):
            r = np.zeros(d)
            r[n + k], r[n + p + k] = sign, -1.0
            rows.append(r)
            lower.append(-np.inf)
            upper.append(0.0)
    lo = np.concatenate((np.full(n, lim.k_min), np.full(p, -lim.k_max)))  # type: ignore[attr-defined]
    hi = np.concatenate((np.full(n, lim.k_max), np.full(p, lim.k_max)))  # type: ignore[attr-defined]
    if K_prev is not None and lim.max_step is not None:  # type: ignore[attr-defined]
        prev = np.concatenate((np.diag(K_prev), K_prev[iu]))
        lo = np.maximum(lo, prev - lim.max_step)  # type: ignore[attr-defined]
        hi = np.minimum(hi, prev + lim.max_step)  # type: ignore[attr-defined]
    for k in range(n + p):
        r = np.zeros(d)
        r[k] = 1.0
        rows.append(r)
        lower.append(float(lo[k]))
        upper.append(float(hi[k]))
    return P, q, np.array(rows), np.array(lower), np.array(upper)


@settings(max_examples=30, deadline=None)
@given(n=st.sampled_from([2, 3, 10]), seed=st.integers(0, 1000),
       step=st.sampled_from([None, 0.01]), blend=st.sampled_from([0.0, 0.3]))
def test_the_regularisation_qp_is_the_one_written_row_by_row(
        n: int, seed: int, step: float | None, blend: float) -> None:
    """The rows kept per n give the same QP, bit for bit, as writing them each call."""
    from qprender.stiffness import Regularizer, StiffnessLimits

    rng = np.random.default_rng(seed)
    limits = StiffnessLimits(max_step=step, blend=blend,
                             target=np.eye(n) * 0.5 if blend else None)
    reg = Regularizer(limits)
    for _ in range(3):  # the kept structure serves every call
        K_raw, K_prev = rng.normal(0.05, 0.05, (n, n)), rng.normal(0.05, 0.05, (n, n))
        qp = reg.qp(K_raw, K_prev)
        P, q, G, lower, upper = _qp_oracle(limits, K_raw, K_prev)
        for got, want in ((qp.P, P), (qp.q, q), (qp.G, G), (qp.lower, lower),
                          (qp.upper, upper)):
            assert np.array_equal(got, want)
