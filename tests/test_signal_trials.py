"""benchmarks/signal_trials.py, a few trials per path (the full counts are run by hand and
reported in docs/benchmarks.md): every run sent two stop signals at random offsets ends
with its final frame, on the in-process and the two-process paths."""

from __future__ import annotations

import pytest

from qprender.resources import benchmark_module

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("path", ["in-process", "two-process"])
def test_two_stop_signals_at_random_offsets_never_hang_a_run(path: str) -> None:
    report = benchmark_module("signal_trials").signal_trials(3, path, seed=1)
    assert report.outcomes == {"ok": 3}, report.failures
