"""Estimates of the user's finger stiffness K_st = ∂γ/∂x for
[`OperationalSpace`][qprender.OperationalSpace].

Each estimator has ``update(x, gamma)`` (a pose [rad] and the torque on the finger [N·m])
and ``current()`` (the regularised estimate, an n×n matrix [N·m/rad]), the interface
OperationalSpace takes. A raw estimate is never used as it is: `Regularizer` returns
the nearest symmetric matrix (Frobenius) that satisfies, as QP rows,

- diagonal dominance with a margin: K_ii − Σ_{j≠i} |K_ij| ≥ margin, so K is positive
  definite with every eigenvalue ≥ margin (Gershgorin);
- entry bounds: k_min ≤ K_ii ≤ k_max and |K_ij| ≤ k_max;
- a rate limit against the previous estimate: |K − K_prev| ≤ max_step per entry;
- optionally, a blend toward the rendering stiffness K_i with weight ``blend``.

It is solved through the same solver layer as the rendering QPs. A closed-form fast path
(symmetrise, clamp eigenvalues to [margin, k_max]) agrees with it where the rows are
inactive. When the input is NaN, or the motion carries too little information, an estimator
holds its last good estimate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import guard
from .arrays import FloatArray
from .errors import ConfigurationError
from .problem import QP
from .solvers import make_backend


@dataclass(frozen=True)
class StiffnessLimits:
    """The rows of the regularisation [N·m/rad].

    Attributes:
        margin: diagonal-dominance margin, > 0 (the smallest eigenvalue allowed).
        k_min, k_max: bounds of the diagonal entries (|off-diagonal| ≤ k_max).
        max_step: largest change per entry and update (``None``: no rate limit).
        blend: weight in [0, 1) pulling the estimate toward ``target``.
        target: the matrix to blend toward (e.g. the rendering stiffness K_i).
    """

    margin: float = 0.005
    k_min: float = 0.005
    k_max: float = 1.0
    max_step: float | None = None
    blend: float = 0.0
    target: FloatArray | None = None

    def __post_init__(self) -> None:
        if not 0 < self.margin <= self.k_min < self.k_max:
            raise ConfigurationError("margin", "needs 0 < margin ≤ k_min < k_max "
                                     f"(got {self.margin}, {self.k_min}, {self.k_max})")
        if self.max_step is not None and not self.max_step > 0:
            raise ConfigurationError("max_step", f"must be > 0 (got {self.max_step})")
        if not 0.0 <= self.blend < 1.0:
            raise ConfigurationError("blend", f"must be in [0, 1) (got {self.blend})")
        if self.blend > 0 and self.target is None:
            raise ConfigurationError("target", "a blend needs a target matrix")


class Regularizer:
    """The nearest admissible K_st to a raw estimate (see the module docstring).

    Args:
        limits: the rows.
        solver: a QP solver name (not ``closed-form``); default ``daqp``.
    """

    def __init__(self, limits: StiffnessLimits | None = None, solver: str = "daqp") -> None:
        self.limits = limits or StiffnessLimits()
        self.solver = solver
        self._backend = make_backend(solver)
        self._structures: dict[int, tuple[Any, ...]] = {}

    def _structure(self, n: int) -> tuple[Any, ...]:
        """What the QP of an n×n estimate has whatever the estimate: the upper triangle's
        indices, P, the rows (dominance, |K_ij| ≤ t_ij, then the box on each entry) and
        the bounds of the rows before the box, and the box without a rate limit. Made once
        per n (the rows of one QP took 170 µs to write here; the solve 40 µs)."""
        cached = self._structures.get(n)
        if cached is not None:
            return cached
        lim = self.limits
        iu = np.triu_indices(n, 1)
        p = len(iu[0])
        d = n + 2 * p
        P = np.diag(np.concatenate((np.ones(n), 2.0 * np.ones(p), 1e-9 * np.ones(p))))
        rows, lower, upper = [], [], []

        def row(coeffs: dict[int, float], lo: float, hi: float) -> None:
            r = np.zeros(d)
            for k, v in coeffs.items():
                r[k] += v
            rows.append(r)
            lower.append(lo)
            upper.append(hi)

        pair = {(int(i), int(j)): k for k, (i, j) in enumerate(zip(*iu, strict=True))}
        for i in range(n):  # K_ii − Σ t_ij ≥ margin
            coeffs = {i: 1.0}
            for j in range(n):
                if j != i:
                    coeffs[n + p + pair[(min(i, j), max(i, j))]] = -1.0
            row(coeffs, lim.margin, np.inf)
        for k in range(p):  # |K_ij| ≤ t_ij
            row({n + k: 1.0, n + p + k: -1.0}, -np.inf, 0.0)
            row({n + k: -1.0, n + p + k: -1.0}, -np.inf, 0.0)
        for k in range(n + p):  # the box on each entry (its bounds: per call)
            row({k: 1.0}, 0.0, 0.0)
        lo = np.concatenate((np.full(n, lim.k_min), np.full(p, -lim.k_max)))
        hi = np.concatenate((np.full(n, lim.k_max), np.full(p, lim.k_max)))
        fixed = len(lower) - (n + p)
        cached = (iu, p, d, P, np.array(rows), np.array(lower[:fixed]),
                  np.array(upper[:fixed]), lo, hi)
        self._structures[n] = cached
        return cached

    def qp(self, K_raw: FloatArray, K_prev: FloatArray | None) -> QP:
        """The regularisation QP on z = (diagonal, upper off-diagonals, their bounds t)."""
        lim, n = self.limits, K_raw.shape[0]
        iu, p, d, P, G, fixed_lower, fixed_upper, lo, hi = self._structure(n)
        S = 0.5 * (K_raw + K_raw.T)
        w = 1.0 - lim.blend
        T = lim.target if lim.target is not None else S
        goal = w * S + (1.0 - w) * T  # minimiser of w‖K − S‖² + (1 − w)‖K − T‖²
        q = -P[: n + p, : n + p] @ np.concatenate((np.diag(goal), goal[iu]))
        q = np.concatenate((q, np.zeros(p)))
        if K_prev is not None and lim.max_step is not None:
            prev = np.concatenate((np.diag(K_prev), K_prev[iu]))
            lo, hi = np.maximum(lo, prev - lim.max_step), np.minimum(hi, prev + lim.max_step)
        return QP(P.copy(), q, np.zeros((0, d)), np.zeros(0), G.copy(),
                  np.concatenate((fixed_lower, lo)), np.concatenate((fixed_upper, hi)))

    def regularize(self, K_raw: ArrayLike, K_prev: ArrayLike | None = None) -> FloatArray | None:
        """The regularised estimate, or ``None`` when the raw one is unusable (NaN) or the
        QP has no accepted answer (the caller then holds its last good estimate)."""
        K = np.asarray(K_raw, dtype=np.float64)
        if K.ndim != 2 or K.shape[0] != K.shape[1] or not np.isfinite(K).all():
            return None
        prev = None if K_prev is None else np.asarray(K_prev, dtype=np.float64)
        qp = self.qp(K, prev)
        try:
            result = self._backend.solve_qp(qp)
        except Exception:  # a solver failing is a hold, never an exception in the loop
            self._backend.reset()
            return None
        z = result.z
        if (z is None or not result.found or not np.isfinite(z).all()
                or guard.inequality_violation(qp, z) > 1.0):
            return None
        n = K.shape[0]
        iu = np.triu_indices(n, 1)
        out = np.diag(z[:n])
        out[iu] = z[n: n + len(iu[0])]
        out[(iu[1], iu[0])] = z[n: n + len(iu[0])]
        return out


class _Estimator:
    """Shared holding logic: regularise each new raw estimate, keep the last good one."""

    def __init__(self, initial: ArrayLike, regularizer: Regularizer | None) -> None:
        self.regularizer = regularizer or Regularizer()
        K0 = self.regularizer.regularize(np.asarray(initial, dtype=np.float64))
        if K0 is None:
            raise ConfigurationError("initial", "the initial estimate cannot be regularised")
        self._K = K0
        self.held = 0  #: updates that held the last estimate
        self.samples = 0  #: updates with finite data
        self.accepted = 0  #: updates that changed the estimate

    def current(self) -> FloatArray:
        """The regularised estimate [N·m/rad] (symmetric, eigenvalues ≥ margin)."""
        K: FloatArray = self._K.copy()
        return K

    @property
    def identified(self) -> bool:
        """Whether any sample has moved the estimate off its initial value (if not, the
        rendering has used the prior all along)."""
        return self.accepted > 0

    def identification(self) -> dict[str, float]:
        """How the estimate fared: ``samples``, ``accepted`` and ``held`` updates,
        ``identified`` (1 or 0) and, where the estimator measures it, ``excitation``:
        the largest excitation seen over its threshold (below 1: never identifiable)."""
        return {"samples": float(self.samples), "accepted": float(self.accepted),
                "held": float(self.held), "identified": float(self.identified),
                "excitation": float("nan")}

    def _accept(self, K_raw: FloatArray | None) -> None:
        K = None if K_raw is None else self.regularizer.regularize(K_raw, self._K)
        if K is None:
            self.held += 1
        else:
            self._K = K
            self.accepted += 1


class DifferenceQuotient(_Estimator):
    """The paper's estimate: K_ii = Δγ_i / Δx_i between consecutive samples (diagonal).

    A joint whose |Δx_i| is below ``min_dx`` keeps its previous value: with a 12-bit
    potentiometer the pose moves in steps of 0.35–1.1° in q2, and dividing by such steps (or
    by zero) is noise.

    Args:
        initial: starting estimate [N·m/rad].
        min_dx: smallest pose change that updates a joint [rad].
        regularizer: see `Regularizer`.
    """

    def __init__(self, initial: ArrayLike, min_dx: float = np.radians(1.0),
                 regularizer: Regularizer | None = None) -> None:
        super().__init__(initial, regularizer)
        self.min_dx = float(min_dx)
        self._last: tuple[FloatArray, FloatArray] | None = None

    def update(self, x: ArrayLike, gamma: ArrayLike) -> None:
        xv, gv = np.asarray(x, dtype=np.float64), np.asarray(gamma, dtype=np.float64)
        if not (np.isfinite(xv).all() and np.isfinite(gv).all()):
            self.held += 1
            return
        self.samples += 1
        if self._last is None:
            self._last = (xv, gv)
            return
        dx, dg = xv - self._last[0], gv - self._last[1]
        moved = np.abs(dx) >= self.min_dx
        if not moved.any():
            return  # too little motion: neither a new estimate nor a new reference
        raw = self._K.copy()
        idx = np.flatnonzero(moved)
        raw[idx, idx] = dg[idx] / dx[idx]
        self._accept(raw)
        self._last = (np.where(moved, xv, self._last[0]), np.where(moved, gv, self._last[1]))


class RlsRows:
    """The state of B recursive least-squares estimators, one row each, which
    [`rls_rows()`][qprender.kernels.estimators.rls_rows] updates in one call: a lone
    `RecursiveLeastSquares` is a row of its own, and `stack()` makes one state of
    several (the batch engine's), each estimator then reading and writing its row.

    Attributes:
        theta: (B, n + 1, n): K's columns, then the offset b. P: (B, n + 1, n + 1).
        mean, last: the pose's mean and the last pose taken (B, n). cov: (B, n, n).
        flags: `HAS_LAST` | `HAS_MEAN` per row. peak, excitation: (B,) [rad²].
        forgetting, window, min_dx: each row's parameters (B,).
    """

    def __init__(self, rows: int, n: int) -> None:
        from .kernels import estimators

        self._kernel = estimators.rls_rows
        self.theta, self.P = np.zeros((rows, n + 1, n)), np.zeros((rows, n + 1, n + 1))
        self.mean, self.last = np.zeros((rows, n)), np.zeros((rows, n))
        self.cov = np.zeros((rows, n, n))
        self.flags = np.zeros(rows, dtype=np.int64)
        self.peak, self.excitation = np.zeros(rows), np.zeros(rows)
        self.forgetting, self.window, self.min_dx = np.ones(rows), np.ones(rows), np.zeros(rows)
        self.status = np.zeros(rows, dtype=np.int64)
        self.x, self.gamma = np.zeros((rows, n)), np.zeros((rows, n))
        self._scratch = np.zeros((2, n + 1))

    _STATE = ("theta", "P", "mean", "last", "cov", "flags", "peak", "excitation",
              "forgetting", "window", "min_dx")

    @classmethod
    def stack(cls, estimators: Sequence[RecursiveLeastSquares]) -> RlsRows:
        """One state of ``estimators`` (same n), each one's row copied in; from now on
        each estimator is that row (its own `update()` still works, on its row)."""
        n = estimators[0].raw.shape[0]
        out = cls(len(estimators), n)
        for b, e in enumerate(estimators):
            rows, i = e._rows, e._row
            for name in cls._STATE:
                getattr(out, name)[b] = getattr(rows, name)[i]
            e._rows, e._row = out, b
        return out

    def update(self, rows: slice = slice(None)) -> None:
        """One sample of every row of ``rows`` (default: all): `x` and `gamma` (B, n)
        in; `status` and the state out."""
        self._kernel(self.x[rows], self.gamma[rows], self.forgetting[rows],
                     self.window[rows], self.min_dx[rows], self.theta[rows], self.P[rows],
                     self.mean[rows], self.cov[rows], self.last[rows], self.flags[rows],
                     self.excitation[rows], self.peak[rows], self.status[rows],
                     self._scratch)


class RecursiveLeastSquares(_Estimator):
    """Recursive least squares on γ = K x + b (full matrix K and an offset b), with a
    forgetting factor.

    The estimate is held when the recent motion spans too few directions: the smallest
    eigenvalue of the pose covariance over the last ~``excitation_window`` samples
    (exponentially weighted) must be at least ``min_excitation`` [rad²]; a 2×2 K_st from
    motion along one direction is not identified. Updates without new information (NaN, or
    a pose change below ``min_dx``) are skipped, so the covariance of the estimate does not
    wind up. The update is compiled
    ([`rls_rows()`][qprender.kernels.estimators.rls_rows]) on the estimator's row of an
    `RlsRows` state.

    Args:
        initial: starting estimate [N·m/rad].
        forgetting: λ in (0, 1]; the memory is about 1/(1 − λ) samples.
        min_excitation: see above [rad²].
        min_dx: smallest pose change that counts as a new sample [rad].
        excitation_window: memory of the excitation measure [samples].
        regularizer: see `Regularizer`.
    """

    def __init__(self, initial: ArrayLike, forgetting: float = 0.999,
                 min_excitation: float = np.radians(1.0) ** 2, min_dx: float = 1e-4,
                 excitation_window: int = 1000,
                 regularizer: Regularizer | None = None) -> None:
        super().__init__(initial, regularizer)
        if not 0.0 < forgetting <= 1.0:
            raise ConfigurationError("forgetting", f"must be in (0, 1] (got {forgetting})")
        n = self._K.shape[0]
        self.forgetting, self.min_excitation, self.min_dx = forgetting, min_excitation, min_dx
        self._rows, self._row = RlsRows(1, n), 0
        rows = self._rows
        rows.theta[0] = np.vstack((self._K.T, np.zeros((1, n))))  # rows: K columns, then b
        rows.P[0] = np.eye(n + 1) * 1e3
        rows.forgetting[0] = forgetting
        rows.window[0] = 1.0 - 1.0 / max(int(excitation_window), 2)
        rows.min_dx[0] = min_dx

    @property
    def peak_excitation(self) -> float:
        """The largest excitation seen so far [rad²]."""
        return float(self._rows.peak[self._row])

    def identification(self) -> dict[str, float]:
        out = super().identification()
        out["excitation"] = (self.peak_excitation / self.min_excitation
                             if self.min_excitation > 0 else float("inf"))
        return out

    @property
    def raw(self) -> FloatArray:
        """The unregularised least-squares K [N·m/rad]."""
        n = self._K.shape[0]
        K: FloatArray = self._rows.theta[self._row, :n].T.copy()
        return K

    @property
    def excitation(self) -> float:
        """Smallest eigenvalue of the recent pose covariance [rad²]."""
        return float(np.linalg.eigvalsh(self._rows.cov[self._row])[0])

    def update(self, x: ArrayLike, gamma: ArrayLike) -> None:
        rows, i = self._rows, self._row
        n = self._K.shape[0]
        rows.x[i] = np.broadcast_to(np.asarray(x, dtype=np.float64).reshape(-1), (n,))
        rows.gamma[i] = np.broadcast_to(np.asarray(gamma, dtype=np.float64).reshape(-1),
                                        (n,))
        rows.update(slice(i, i + 1))
        self.taken(int(rows.status[i]))

    def taken(self, status: int) -> None:
        """What follows the kernel's update of this estimator's row (its ``status``):
        the counters, and the raw estimate regularised when the motion excites it
        enough."""
        from .kernels.estimators import NOT_FINITE, SKIPPED

        if status == NOT_FINITE:
            self.held += 1
            return
        self.samples += 1
        if status == SKIPPED:
            return
        if float(self._rows.excitation[self._row]) < self.min_excitation:
            self.held += 1
            return
        self._accept(self.raw)


def identification(estimator: object) -> dict[str, float] | None:
    """An estimator's ``identification()`` report, or ``None`` for anything that has none
    (no estimator, a fixed K_st, a user's estimator without the method)."""
    report = getattr(estimator, "identification", None)
    return report() if callable(report) else None
