"""Durations summarised in fixed memory: a log-binned histogram for the runner's statistics.

A run of any length keeps the same few kilobytes: every duration falls in one of
``BINS_PER_DECADE`` bins per decade between `LOW` and `HIGH` seconds, so a
quantile is known to within one bin (0.58 % of its value); the count, the sum and the
largest value are exact. Two summaries merge by adding their counts.
"""

from __future__ import annotations

import math

import numpy as np

#: The smallest duration told apart from zero [s]; anything shorter counts in the first bin.
LOW = 1e-7
#: The largest duration binned [s]; anything longer counts in the last bin (``max`` is exact).
HIGH = 1e3
BINS_PER_DECADE = 400
_DECADES = round(math.log10(HIGH / LOW))
_LOG_LOW = math.log10(LOW)


class Durations:
    """Count, sum, largest value and a histogram of durations [s] (module docstring)."""

    __slots__ = ("count", "counts", "largest", "total")

    def __init__(self) -> None:
        self.counts = np.zeros(_DECADES * BINS_PER_DECADE + 1, dtype=np.int64)
        self.count = 0
        self.total = 0.0
        self.largest = 0.0

    def add(self, value: float) -> None:
        """Count one duration [s] (NaN is not counted)."""
        if value != value:  # NaN
            return
        self.count += 1
        self.total += value
        if value > self.largest:
            self.largest = value
        if value <= LOW:
            i = 0
        else:
            i = min(int((math.log10(value) - _LOG_LOW) * BINS_PER_DECADE) + 1,
                    self.counts.size - 1)
        self.counts[i] += 1

    def merge(self, other: Durations) -> None:
        """Add the durations ``other`` counted."""
        self.counts += other.counts
        self.count += other.count
        self.total += other.total
        self.largest = max(self.largest, other.largest)

    def quantile(self, q: float) -> float:
        """The ``q``-quantile (0 ≤ q ≤ 1) [s], to within one bin: the geometric middle of
        the bin that holds it, never above the largest value; 0 when nothing was counted
        or the quantile is in the first bin (≤ `LOW`), the largest value when it is
        beyond `HIGH`."""
        if not 0.0 <= q <= 1.0:
            raise ValueError(f"q must be in [0, 1], got {q}")
        if self.count == 0:
            return 0.0
        rank = max(1, math.ceil(q * self.count))
        i = int(np.searchsorted(np.cumsum(self.counts), rank))
        if i == 0:
            return 0.0
        if i == self.counts.size - 1:  # beyond HIGH: the one exact value there is
            return self.largest
        middle = 10.0 ** (_LOG_LOW + (i - 0.5) / BINS_PER_DECADE)
        return float(min(middle, self.largest))

    @property
    def median(self) -> float:
        """The median [s] (`quantile()` 0.5)."""
        return self.quantile(0.5)

    @property
    def mean(self) -> float:
        """The exact mean [s] (0 when nothing was counted)."""
        return self.total / self.count if self.count else 0.0
