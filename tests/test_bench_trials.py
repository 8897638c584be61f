"""The repeated-start benchmarks of the safety round, a few trials each (the full counts are
run by hand and reported in docs/benchmarks.md): the host arms on every start of the
shipped bench beside a CPU hog (benchmarks/bench_starts.py), and every run sent two stop
signals at random offsets ends with its final frame, on the in-process and the two-process
paths (benchmarks/signal_trials.py)."""

from __future__ import annotations

import pytest

from qprender.resources import benchmark_module

pytestmark = pytest.mark.slow


def test_the_bench_arms_on_every_start_beside_a_cpu_hog() -> None:
    report = benchmark_module("bench_starts").bench_starts(3, hog=2, duration=0.3)
    assert report.outcomes == {"armed": 3}, report.failures
    assert report.handshake_faults == 0


@pytest.mark.parametrize("path", ["in-process", "two-process"])
def test_two_stop_signals_at_random_offsets_never_hang_a_run(path: str) -> None:
    report = benchmark_module("signal_trials").signal_trials(3, path, seed=1)
    assert report.outcomes == {"ok": 3}, report.failures
