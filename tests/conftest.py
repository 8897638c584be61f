"""Shared test settings and the per-solver deviation report."""

from __future__ import annotations

import os
from collections import defaultdict

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "default", deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.register_profile("thorough", deadline=None, suppress_health_check=[HealthCheck.too_slow],
                          max_examples=2000)
settings.load_profile(os.environ.get("QPRENDER_HYPOTHESIS", "default"))

#: solver name → largest relative deviation from the reference seen in the tests
DEVIATIONS: dict[str, float] = defaultdict(float)


@pytest.fixture(autouse=True)
def no_leaked_virtual_buses():  # type: ignore[no-untyped-def]
    """Fail any test that leaves a python-can virtual bus open (as python-can's own tests
    do)."""
    from can.interfaces import virtual

    before = set(virtual.channels)
    yield
    leaked = set(virtual.channels) - before
    assert not leaked, f"virtual CAN buses left open: {sorted(leaked)}"


def record_deviation(solver: str, value: float) -> None:
    """Keep the largest deviation seen per solver for the end-of-run report."""
    DEVIATIONS[solver] = max(DEVIATIONS[solver], float(value))


def pytest_terminal_summary(terminalreporter):  # type: ignore[no-untyped-def]
    if not DEVIATIONS:
        return
    terminalreporter.section("largest solver deviation from the closed form / exact clip")
    for name in sorted(DEVIATIONS):
        terminalreporter.write_line(
            f"{name:30s} {DEVIATIONS[name]:.3e}  (relative to ‖γ_d‖ or |τ_ref|)")
