"""benchmarks/bench_starts.py, a few trials (the full count is run by hand and reported in
docs/benchmarks.md): the host arms on every start of the shipped two-process bench beside a
CPU hog."""

from __future__ import annotations

import pytest

from qprender.resources import benchmark_module

pytestmark = pytest.mark.slow


def test_the_bench_arms_on_every_start_beside_a_cpu_hog() -> None:
    report = benchmark_module("bench_starts").bench_starts(3, hog=2, duration=0.3)
    assert report.outcomes == {"armed": 3}, report.failures
    assert report.handshake_faults == 0
