"""Durations (qprender.control.durations): the run's step times counted in fixed memory,
in log-spaced bins whose quantiles are within one bin of the order statistic."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from qprender.control.durations import BINS_PER_DECADE, LOW, Durations

#: One bin of `Durations`, as a ratio.
BIN = 10.0 ** (1.0 / BINS_PER_DECADE)
durations = st.lists(st.floats(min_value=0.0, max_value=10.0, allow_nan=False), min_size=1,
                     max_size=400)


@given(durations, st.floats(min_value=0.0, max_value=1.0))
@settings(max_examples=200, deadline=None)
def test_a_quantile_is_within_one_bin_of_the_order_statistic(values: list[float],
                                                              q: float) -> None:
    d = Durations()
    for v in values:
        d.add(v)
    exact = sorted(values)[max(1, math.ceil(q * len(values))) - 1]
    got = d.quantile(q)
    if exact <= LOW:
        assert got == 0.0
    else:
        assert exact / BIN <= got <= exact * BIN
    assert d.count == len(values) and d.largest == max(values)
    assert math.isclose(d.mean, sum(values) / len(values), rel_tol=1e-12, abs_tol=1e-300)


@given(durations, durations)
@settings(max_examples=50, deadline=None)
def test_merged_durations_equal_durations_counted_together(a: list[float],
                                                           b: list[float]) -> None:
    left, right, both = Durations(), Durations(), Durations()
    for v in a:
        left.add(v)
        both.add(v)
    for v in b:
        right.add(v)
        both.add(v)
    left.merge(right)
    np.testing.assert_array_equal(left.counts, both.counts)
    assert left.count == both.count and left.largest == both.largest
    assert left.quantile(0.99) == both.quantile(0.99)


def test_durations_ignore_nan_and_clamp_the_extremes() -> None:
    d = Durations()
    for v in (float("nan"), 0.0, 1e-9, 5e3):
        d.add(v)
    assert d.count == 3 and d.largest == 5e3
    assert d.quantile(0.0) == 0.0 and d.quantile(1.0) == 5e3  # never above the largest
    assert Durations().quantile(0.5) == 0.0 and Durations().mean == 0.0
