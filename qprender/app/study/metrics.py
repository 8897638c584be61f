"""Study metrics and statistics.

Errors are normalised as RMS(e)/RMS(reference) — per joint over time, and overall over
joints and time — instead of the paper's pointwise (τ − τ_d)/τ_d, which divides by zero
whenever the reference crosses 0 (docs/study.md). A reference that is identically 0 gives NaN,
never inf.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from ...arrays import FloatArray
from .results import (  # defined with the study's other data, used here
    CONFIDENCE as CONFIDENCE,
)
from .results import (
    CORRECTION as CORRECTION,
)
from .results import (
    IDENTICAL_RTOL as IDENTICAL_RTOL,
)
from .results import (
    MIN_SUBJECTS_FOR_STARS as MIN_SUBJECTS_FOR_STARS,
)
from .results import (
    PairedTest as PairedTest,
)


def rms(values: ArrayLike, axis: int | None = 0) -> FloatArray:
    """Root mean square along ``axis`` (over everything with ``None``)."""
    v = np.asarray(values, dtype=np.float64)
    out: FloatArray = np.sqrt(np.mean(v * v, axis=axis))
    return out


#: A joint whose reference RMS is at most this fraction of the largest joint's, or at most
#: `REFERENCE_ATOL`, has no reference: its ratio is NaN. A reference that is zero but for
#: round-off (a proxy torque of 1e-17 N·m before any contact) would otherwise give a ratio
#: of 1e14 that measures only the round-off (and differs between two eliminations of the
#: same system: seen between the study's engines).
REFERENCE_FLOOR = 1e-9
#: The absolute floor of a reference's RMS [N·m or rad]: far below any torque or pose a
#: trial renders (1e-4–1), far above round-off (1e-17).
REFERENCE_ATOL = 1e-12


def rms_ratio(error: ArrayLike, reference: ArrayLike) -> tuple[FloatArray, float]:
    """RMS(error)/RMS(reference) per joint (columns of (T, n) arrays) and overall.

    Returns NaN where the reference's RMS is at most `REFERENCE_ATOL` or
    `REFERENCE_FLOOR` of the largest joint's (0, or round-off: no reference).
    """
    e = np.atleast_2d(np.asarray(error, dtype=np.float64))
    r = np.atleast_2d(np.asarray(reference, dtype=np.float64))
    if e.shape != r.shape:
        raise ValueError(f"error and reference shapes differ: {e.shape} vs {r.shape}")
    num, den = rms(e), rms(r)
    largest = float(np.max(den, initial=0.0)) if np.all(np.isfinite(den)) else np.inf
    has = den > max(REFERENCE_FLOOR * largest, REFERENCE_ATOL)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_joint = np.where(has, num / np.where(has, den, 1.0), np.nan)
        total_den = float(rms(r, axis=None))
        overall = (float(rms(e, axis=None)) / total_den if total_den > REFERENCE_ATOL
                   else float("nan"))
    return per_joint, overall


def paired_t(a: ArrayLike, b: ArrayLike, name_a: str = "a", name_b: str = "b",
             metric: str = "") -> PairedTest:
    """``scipy.stats.ttest_rel`` on per-subject values of two conditions (same order), with
    the effect size d_z and the confidence interval of the mean difference; conditions
    whose values agree to `IDENTICAL_RTOL` are flagged instead of tested.

    Raises:
        ValueError: the two samples differ in length or have fewer than 2 subjects.
    """
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1 or x.size < 2:
        raise ValueError(f"paired t-test needs two equal-length samples of ≥ 2 subjects, got "
                         f"{x.shape} and {y.shape}")
    d = x - y
    mean = float(np.mean(d))
    scale = max(float(np.max(np.abs(x))), float(np.max(np.abs(y))), 1e-300)
    if float(np.max(np.abs(d))) <= IDENTICAL_RTOL * scale:
        nan = float("nan")
        return PairedTest(name_a, name_b, metric, mean, nan, nan, int(x.size), nan, mean, mean,
                          nan, identical=True)
    res = stats.ttest_rel(x, y)
    ci = res.confidence_interval(CONFIDENCE)
    sd = float(np.std(d, ddof=1))
    p = float(res.pvalue)
    return PairedTest(name_a, name_b, metric, mean, float(res.statistic), p, int(x.size),
                      mean / sd if sd > 0 else float("nan"), float(ci.low), float(ci.high), p)


def mean_ci(values: ArrayLike) -> tuple[float, float, float]:
    """The mean of per-subject values and its `CONFIDENCE` interval (Student's t over the
    subjects; the interval is the mean itself for one subject, NaN for none)."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan"), float("nan")
    mean = float(np.mean(v))
    if v.size < 2:
        return mean, mean, mean
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, v.size - 1) * stats.sem(v))
    return mean, mean - half, mean + half


def adjust(tests: list[PairedTest]) -> list[PairedTest]:
    """The tests with ``p_adjusted`` for multiple comparisons over the whole list, by
    Benjamini–Hochberg (``scipy.stats.false_discovery_control``). Identical conditions and
    NaN p-values are not part of the family."""
    family = [i for i, t in enumerate(tests) if not t.identical and np.isfinite(t.p)]
    out = list(tests)
    if family:
        adjusted = stats.false_discovery_control([tests[i].p for i in family], method="bh")
        for i, p in zip(family, adjusted.tolist(), strict=True):
            out[i] = dataclasses.replace(tests[i], p_adjusted=float(p))
    return out


def all_pairs(values: dict[str, ArrayLike], metric: str) -> list[PairedTest]:
    """A paired test for every pair of strategies in ``values`` (name → per-subject)."""
    return [paired_t(values[a], values[b], a, b, metric)
            for a, b in itertools.combinations(values, 2)]
