"""CPU affinity and real-time priority of the paced loop (control.cpu,
control.realtime_priority): applied only when asked, refused with the field named when the
machine does not allow them, restored afterwards."""

from __future__ import annotations

import os
from typing import Any

import pytest

from qprender.control.scheduling import SchedulingError, scheduled


def test_nothing_asked_nothing_set() -> None:
    before = os.sched_getaffinity(0)
    with scheduled() as placed:
        assert placed == []
    assert os.sched_getaffinity(0) == before


def test_the_affinity_is_set_then_restored() -> None:
    before = os.sched_getaffinity(0)
    cpu = min(before)
    with scheduled(cpu=cpu) as placed:
        assert os.sched_getaffinity(0) == {cpu}
        assert placed == [f"pinned to CPU {cpu}"]
    assert os.sched_getaffinity(0) == before


def test_a_cpu_this_process_cannot_use_is_refused() -> None:
    missing = max(os.sched_getaffinity(0)) + 1
    with pytest.raises(SchedulingError, match=r"control\.cpu: CPU .* is not available"), \
            scheduled(cpu=missing):
        pass


def test_real_time_priority_is_refused_on_the_simulated_clock() -> None:
    with pytest.raises(SchedulingError, match=r"control\.realtime_priority: needs a paced"), \
            scheduled(priority=10, paced=False):
        pass


def test_a_priority_the_user_may_not_have_is_refused_with_what_would_allow_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    def denied(*args: Any) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", denied)
    with pytest.raises(SchedulingError, match=r"not permitted for this user.*rtprio"), \
            scheduled(priority=10):
        pass


def test_the_priority_is_set_then_the_previous_scheduler_restored(
        monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[int, int]] = []
    monkeypatch.setattr(os, "sched_setscheduler",
                        lambda pid, policy, param: calls.append((policy,
                                                                 param.sched_priority)))
    previous = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    with scheduled(priority=20) as placed:
        assert placed == ["SCHED_FIFO priority 20"]
        assert calls == [(os.SCHED_FIFO, 20)]
    assert calls[-1] == previous
