"""Control-step benchmark: one full controller step (read → kinematics → render → safety
filter) on the simulated device and on the CAN device over python-can's ``virtual`` bus,
one finger and five; and real-time pacing at 1 kHz against an empty loop paced the same
way, in the same run.

A step's compute time is the controller's own ``compute_time`` (read up to the write; the
simulator's physics and the emulator's firmware run inside ``write`` and are not counted).
Wall time per step, physics included, is reported beside it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from qprender.app.assembly import build_controller, build_device
from qprender.app.config import load_config
from qprender.control import MonotonicClock
from qprender.control.runner import RunStats, run_realtime, run_simulated
from qprender.control.summary import ComputeTimes
from qprender.resources import devices_dir

#: (row name, device folder, configuration) of the control-step rows.
SETUPS = (
    ("one finger, simulator", "index_finger", "grasp-force-space.yaml"),
    ("one finger, CAN (virtual)", "index_finger", "grasp-force-space-can.yaml"),
    ("five fingers, simulator", "hand", "grasp-force-space.yaml"),
    ("five fingers, CAN (virtual)", "hand", "grasp-force-space-can.yaml"),
)
#: The periods whose budget the fraction-within columns count [s].
BUDGETS = (1e-3, 0.2e-3)


@dataclass
class StepRow:
    setup: str
    solver: str
    steps: int
    median_us: float
    p99_us: float
    max_us: float
    within_1ms: float
    within_200us: float
    wall_per_step_us: float


@dataclass
class PacingRow:
    loop: str
    seconds: float
    steps: int
    deadline_misses: int
    lateness_median_us: float
    lateness_p99_us: float
    lateness_max_us: float
    compute_median_us: float
    compute_p99_us: float


def control_steps(quick: bool = False) -> list[StepRow]:
    """Time the controller step of every setup in `SETUPS`."""
    steps = 400 if quick else 3000
    warmup = steps // 10
    rows = []
    for name, device, config in SETUPS:
        run = load_config(devices_dir() / device / "configs" / config)
        with ExitStack() as stack:
            dev, sim = build_device(run, None, stack)
            controller = build_controller(run, dev, sim)
            controller.records = None
            times = ComputeTimes()
            controller.add_listener(times)
            t0 = time.perf_counter()
            run_simulated(controller, steps)
            wall = time.perf_counter() - t0
        c = np.asarray(times[warmup:])
        rows.append(StepRow(
            name, run.solver, len(c), float(np.median(c)) * 1e6,
            float(np.percentile(c, 99)) * 1e6, float(np.max(c)) * 1e6,
            float(np.mean(c <= BUDGETS[0])), float(np.mean(c <= BUDGETS[1])),
            wall / steps * 1e6))
    return rows


@dataclass
class _Idle:
    """What an empty loop's step returns: no work."""

    compute_time: float = 0.0


class EmptyLoop:
    """A loop body that does nothing, paced by the same runner as the controller."""

    def start(self, clock: Callable[[], float] | None = None) -> None:
        """Nothing to arm."""

    def step(self, now: float | None = None, deadline_misses: int = 0) -> _Idle:
        return _Idle()


def _pacing_row(loop: str, seconds: float, stats: RunStats) -> PacingRow:
    s = stats.summary()  # quantiles to within 0.6 % (the runner keeps no per-step lists)
    return PacingRow(loop, seconds, stats.steps, stats.deadline_misses,
                     s["lateness_median_us"], s["lateness_p99_us"], s["lateness_max_us"],
                     s["compute_median_us"], s["compute_p99_us"])


def pacing(quick: bool = False, rounds: int | None = None) -> list[PacingRow]:
    """The real-time runner at 1 kHz on the default configuration (one finger, simulator)
    against an empty loop, alternating ``rounds`` times so that both see the same machine
    (this VM stalls for 14–90 ms now and then). One row per loop, summed over rounds."""
    seconds = 1.0 if quick else 5.0
    rounds = rounds if rounds is not None else (1 if quick else 3)
    dt = 1e-3
    steps = round(seconds / dt)
    run = load_config(devices_dir() / "index_finger" / "configs" / "grasp-force-space.yaml")
    merged = {"empty loop": RunStats(), "controller (one finger, simulator)": RunStats()}
    for _ in range(rounds):
        empty = run_realtime(EmptyLoop(), steps, dt, MonotonicClock())
        with ExitStack() as stack:
            dev, sim = build_device(run, None, stack)
            controller = build_controller(run, dev, sim)
            controller.records = None  # as `qprender run` runs it
            ctrl = run_realtime(controller, steps, dt, MonotonicClock())
        for key, stats in zip(merged, (empty, ctrl), strict=True):
            merged[key].merge(stats)
    return [_pacing_row(k, seconds * rounds, s) for k, s in merged.items()]


def miss_ratio(rows: list[PacingRow]) -> float | None:
    """The controller's missed deadlines over the empty loop's (``None`` when the empty
    loop missed none: then the counts speak for themselves)."""
    empty, ctrl = rows[0].deadline_misses, rows[1].deadline_misses
    return None if empty == 0 else ctrl / empty


def to_rows(rows: list[Any]) -> list[dict[str, Any]]:
    return [asdict(r) for r in rows]
