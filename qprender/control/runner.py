"""Loop runners: a simulated clock (as fast as possible, deterministic) and real-time pacing.

Both call the loop body's ``start`` (the device's arming handshake) immediately before the
first period, so that nothing slow (building the log, the progress display) lies between
arming and the loop. Real-time pacing sleeps until shortly before each tick, then spins
(``time.sleep`` wakes 50–100 µs late here). After a stall it does not catch up with a burst
of steps: the ticks that passed are skipped and counted as deadline misses, and the step is
told how many were missed just before it (the safety filter counts them in a row and over a
window) and the tick's time on the runner's clock (the sample's age at the write is measured
from it). Timing is tested with an injected clock, never with wall-clock thresholds.
"""

from __future__ import annotations

import contextlib
import gc
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Protocol

from .controller import Controller
from .durations import Durations


class Timed(Protocol):
    """What a loop step returns to the runner: its compute time [s]."""

    @property
    def compute_time(self) -> float: ...


class LoopBody(Protocol):
    """Anything the real-time runner can pace: a `Controller`, or an empty loop to
    compare pacing against."""

    def start(self, clock: Callable[[], float] | None = None) -> None: ...

    def step(self, now: float | None = None, deadline_misses: int = 0) -> Timed: ...


class Clock(Protocol):
    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class MonotonicClock:
    """Wall-clock pacing: sleep until ``spin`` seconds before the deadline, then spin."""

    def __init__(self, spin: float = 150e-6) -> None:
        self.spin = spin

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        remaining = t - time.monotonic()
        if remaining > self.spin:
            time.sleep(remaining - self.spin)
        while time.monotonic() < t:
            pass


@dataclass
class RunStats:
    """Per-run statistics in fixed memory ([`Durations`][qprender.control.durations.Durations]:
    exact count and maximum, quantiles to within 0.6 %). Times in seconds."""

    steps: int = 0
    compute: Durations = field(default_factory=Durations)
    lateness: Durations = field(default_factory=Durations)
    deadline_misses: int = 0

    def merge(self, other: RunStats) -> None:
        """Add another run's statistics (rounds of one benchmark)."""
        self.steps += other.steps
        self.deadline_misses += other.deadline_misses
        self.compute.merge(other.compute)
        self.lateness.merge(other.lateness)

    def summary(self) -> dict[str, float]:
        c, late = self.compute, self.lateness
        return {
            "steps": float(self.steps),
            "compute_median_us": c.median * 1e6,
            "compute_p99_us": c.quantile(0.99) * 1e6,
            "compute_max_us": c.largest * 1e6,
            "lateness_median_us": late.median * 1e6,
            "lateness_p99_us": late.quantile(0.99) * 1e6,
            "lateness_max_us": late.largest * 1e6,
            "deadline_misses": float(self.deadline_misses),
        }


def run_simulated(controller: Controller, steps: int,
                  progress: Callable[[int], None] | None = None,
                  stop: Callable[[], bool] | None = None) -> RunStats:
    """The simulated clock: the device's own time base, one step after the other (until
    ``steps``, or until ``stop()`` is true after a step)."""
    stats = RunStats()
    if stop is not None and stop():  # a stop asked for before the first period
        return stats
    controller.start()
    for i in range(steps):
        record = controller.step()
        stats.compute.add(record.compute_time)
        stats.lateness.add(0.0)
        stats.steps += 1
        if progress is not None:
            progress(i)
        if stop is not None and stop():
            break
    return stats


def run_realtime(controller: LoopBody, steps: int, dt: float, clock: Clock,
                 progress: Callable[[int], None] | None = None,
                 stop: Callable[[], bool] | None = None) -> RunStats:
    """Paced at 1/dt against ``clock``: skip (and count) ticks missed after a stall. Ends
    after ``steps``, or when ``stop()`` is true after a step."""
    stats = RunStats()
    with _collector_paused():
        _paced(controller, steps, dt, clock, stats, progress, stop)
    return stats


@contextlib.contextmanager
def _collector_paused() -> Iterator[None]:
    """No garbage-collection pause inside the paced loop: what set-up allocated is frozen
    out of the collector's view, and the collector is off until the loop ends (a full
    collection over a long run's records took over 100 ms here, longer than the firmware's
    heartbeat timeout)."""
    enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()
        gc.unfreeze()


def _paced(controller: LoopBody, steps: int, dt: float, clock: Clock, stats: RunStats,
           progress: Callable[[int], None] | None, stop: Callable[[], bool] | None) -> None:
    if stop is not None and stop():  # a stop asked for before the first period
        return
    controller.start(clock.now)
    start = clock.now()
    tick = 0
    while stats.steps < steps:
        deadline = start + tick * dt
        clock.sleep_until(deadline)
        now = clock.now()
        late = now - deadline
        missed = 0
        if late >= dt:  # the tick's slot has passed: skip the missed ticks, no burst
            missed = int(late // dt)
            tick += missed
            stats.deadline_misses += missed
            late -= missed * dt
        record = controller.step(now=now, deadline_misses=missed)
        stats.compute.add(record.compute_time)
        stats.lateness.add(late)
        stats.steps += 1
        tick += 1
        if progress is not None:
            progress(stats.steps - 1)
        if stop is not None and stop():
            break
