"""The real-time runner (qprender.control.runner), on an injected clock: a stall skips the
ticks it missed instead of bursting them, fewer than K misses in a row do not trip, and no
garbage collection runs inside the paced loop."""

from __future__ import annotations

import pytest

import qprender as qr
from qprender.control import (
    Controller,
    Fault,
    SafetyFilter,
    SafetyLimits,
    SafetyMode,
    run_realtime,
)
from qprender.scenarios import VirtualGrasp
from qprender.sim import Simulator

from .helpers import FINGER_FILE

DEVICE = qr.load_device(FINGER_FILE)
LIMITS = SafetyLimits(max_force=20.0, max_slew=2000.0, engage_time=0.05, hold_periods=3,
                      max_deadline_misses=4)
DT = 1e-3


class FakeClock:
    """An injected clock: sleeping advances time; ``stall`` adds a pause before a tick."""

    def __init__(self, stalls: dict[int, float]) -> None:
        self.t, self.calls, self.stalls = 0.0, 0, stalls

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t) + self.stalls.pop(self.calls, 0.0)
        self.calls += 1


def paced_controller() -> Controller:
    sim = Simulator(DEVICE, seed=0)
    renderer = qr.Renderer(qr.ForceSpace(0.5), [qr.ActuatorSaturation(25.0)])
    return Controller(sim, renderer, VirtualGrasp(), DT, SafetyFilter(LIMITS, 1, DT))


def test_realtime_runner_skips_after_a_stall_instead_of_bursting() -> None:
    ctrl = paced_controller()
    clock = FakeClock({10: 0.0105})  # 10.5 ms stall before tick 10
    stats = run_realtime(ctrl, 40, DT, clock)
    assert stats.steps == 40
    assert stats.deadline_misses == 10  # ticks 10..19 were skipped, not replayed
    assert clock.t == pytest.approx((40 - 1 + 10) * DT)  # no burst: one step per tick
    assert ctrl.safety.mode is SafetyMode.SAFE  # 10 ≥ K = 4 in a row
    assert ctrl.safety.events[0].fault is Fault.DEADLINE_MISSES


def test_fewer_than_k_consecutive_misses_do_not_trip() -> None:
    ctrl = paced_controller()
    stats = run_realtime(ctrl, 30, DT, FakeClock({5: 0.0025, 20: 0.0025}))
    assert stats.deadline_misses == 4
    assert ctrl.safety.mode is not SafetyMode.SAFE


def test_the_paced_loop_runs_without_the_garbage_collector() -> None:
    """No collection pause inside the paced loop (a full one over a long run's records took
    over 100 ms, longer than the firmware's heartbeat timeout); restored afterwards."""
    import gc

    class Probe:
        def __init__(self) -> None:
            self.seen: list[bool] = []

        def start(self, clock: object = None) -> None:
            pass

        def step(self, now: float | None = None, deadline_misses: int = 0) -> object:
            self.seen.append(gc.isenabled())
            return type("Done", (), {"compute_time": 0.0})()

    probe = Probe()
    assert gc.isenabled()
    run_realtime(probe, 5, DT, FakeClock({}))
    assert probe.seen == [False] * 5 and gc.isenabled()
