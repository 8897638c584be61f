"""Study metrics and statistics.

Errors are normalised as RMS(e)/RMS(reference) — per joint over time, and overall over
joints and time — instead of the paper's pointwise (τ − τ_d)/τ_d, which divides by zero
whenever the reference crosses 0 (DESIGN §8). A reference that is identically 0 gives NaN,
never inf.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from ..state import FloatArray


def rms(values: ArrayLike, axis: int | None = 0) -> FloatArray:
    """Root mean square along ``axis`` (over everything with ``None``)."""
    v = np.asarray(values, dtype=np.float64)
    out: FloatArray = np.sqrt(np.mean(v * v, axis=axis))
    return out


def rms_ratio(error: ArrayLike, reference: ArrayLike) -> tuple[FloatArray, float]:
    """RMS(error)/RMS(reference) per joint (columns of (T, n) arrays) and overall.

    Returns NaN where the reference's RMS is 0.
    """
    e = np.atleast_2d(np.asarray(error, dtype=np.float64))
    r = np.atleast_2d(np.asarray(reference, dtype=np.float64))
    if e.shape != r.shape:
        raise ValueError(f"error and reference shapes differ: {e.shape} vs {r.shape}")
    num, den = rms(e), rms(r)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_joint = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
        total_den = float(rms(r, axis=None))
        overall = float(rms(e, axis=None)) / total_den if total_den > 0 else float("nan")
    return per_joint, overall


@dataclass(frozen=True)
class PairedTest:
    """A paired t-test between two strategies over subjects."""

    a: str
    b: str
    metric: str
    mean_difference: float
    t: float
    p: float
    subjects: int

    @property
    def stars(self) -> str:
        """``**`` for p < 0.01, ``*`` for p < 0.05, else empty."""
        return "**" if self.p < 0.01 else "*" if self.p < 0.05 else ""


def paired_t(a: ArrayLike, b: ArrayLike, name_a: str = "a", name_b: str = "b",
             metric: str = "") -> PairedTest:
    """``scipy.stats.ttest_rel`` on per-subject values of two strategies (same order).

    Raises:
        ValueError: the two samples differ in length or have fewer than 2 subjects.
    """
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1 or x.size < 2:
        raise ValueError(f"paired t-test needs two equal-length samples of ≥ 2 subjects, got "
                         f"{x.shape} and {y.shape}")
    res = stats.ttest_rel(x, y)
    return PairedTest(name_a, name_b, metric, float(np.mean(x - y)), float(res.statistic),
                      float(res.pvalue), int(x.size))


def all_pairs(values: dict[str, ArrayLike], metric: str) -> list[PairedTest]:
    """A paired test for every pair of strategies in ``values`` (name → per-subject)."""
    return [paired_t(values[a], values[b], a, b, metric)
            for a, b in itertools.combinations(values, 2)]
