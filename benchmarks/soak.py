"""The soak: a long simulated run with random targets, random user stiffness and random
faults, checking every command and every reaction, with memory and pauses measured.

The default configuration (one simulated finger, ForceSpace on DAQP, saturation at 25 N)
runs on the simulated clock. Every ``segment`` seconds a new random target pose and a new
random passive stiffness of the simulated finger are drawn. Faults are injected into the
measurement on a random schedule: NaN or inf readings (one slot, for 1–8 periods), a stale
(repeated, older) sample, and a device fault. After the safe state the soak re-arms, so the
ramp and the arming are exercised again.

Checked at every step: the command is finite and within ±max_force; a step with an injected
fault reports a fault (or is already in the safe state); after the safe state every command
is zero and disabled. Memory: the resident size (``/proc/self/statm``) after a warm-up
(the first tenth of the run, at most 10 s) and at the end, and, with ``trace``,
tracemalloc's traced size (it slows Python several times); the longest step and the longest
garbage-collection pause are reported. No records are kept (each is checked as it comes);
the safety events are counted and dropped, as a long run's listeners would.

Run it with ``qprender bench --soak SECONDS`` (3600 for the simulated hour).
"""

from __future__ import annotations

import gc
import os
import time
import tracemalloc
from contextlib import ExitStack
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from qprender.app.assembly import build_controller, build_device
from qprender.app.config import load_config
from qprender.control import SafetyMode
from qprender.device import DeviceStatus, Measurement
from qprender.resources import default_config
from qprender.scenarios.base import Scenario


@dataclass
class SoakReport:
    simulated_s: float
    wall_s: float
    steps: int
    injected_faults: int
    unreacted_faults: int
    commands_out_of_limits: int
    safe_states: int
    rearms: int
    events: int
    rss_start_mb: float
    rss_end_mb: float
    traced_start_mb: float
    traced_end_mb: float
    step_max_us: float
    step_p99_us: float
    gc_pause_max_ms: float

    def ok(self) -> bool:
        return self.unreacted_faults == 0 and self.commands_out_of_limits == 0

    def rows(self) -> dict[str, Any]:
        return asdict(self)


class RandomTargets(Scenario):
    """A new random target pose every ``segment`` seconds, inside the workspace."""

    def __init__(self, lower: np.ndarray, upper: np.ndarray, segment: float,
                 rng: np.random.Generator) -> None:
        self.lower, self.upper, self.segment, self.rng = lower, upper, segment, rng
        self.reset()

    def reset(self) -> None:
        self._k = -1
        self._target = 0.5 * (self.lower + self.upper)

    def target(self, t: float, x: np.ndarray) -> np.ndarray:
        k = int(t // self.segment) if np.isfinite(t) else self._k
        if k != self._k:
            self._k = k
            self._target = self.rng.uniform(self.lower, self.upper)
        return self._target

    def user_torque(self, t: float, x: np.ndarray) -> np.ndarray:
        return np.zeros_like(x)


def _rss_mb() -> float:
    try:
        with open("/proc/self/statm", encoding="ascii") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError):
        return float("nan")


class _GcWatch:
    """The longest garbage-collection pause (gc.callbacks)."""

    def __init__(self) -> None:
        self.longest = 0.0
        self._t0 = 0.0

    def __call__(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
        else:
            self.longest = max(self.longest, time.perf_counter() - self._t0)


def soak(seconds: float = 3600.0, seed: int = 0, segment: float = 0.5,
         fault_rate: float = 0.004, trace: bool = False) -> SoakReport:
    """Run the soak for ``seconds`` of simulated time (see the module docstring)."""
    rng = np.random.default_rng(seed)
    run = load_config(default_config())
    with ExitStack() as stack:
        device, sim = build_device(run, seed, stack)
        assert sim is not None
        lo, hi = run.device.kinematics.x_range
        margin = 0.1 * (hi - lo)
        scenario = RandomTargets(lo + margin, hi - margin, segment, rng)
        controller = build_controller(run, device, sim)
        controller.scenario = scenario
        controller.records = None  # checked as they come, not kept
        safety = controller.safety
        limit = safety.limits.max_force
        read = device.read
        schedule: dict[str, Any] = {"left": 0, "kind": ""}
        injected = 0

        def faulty_read() -> Measurement:
            meas = read()
            if schedule["left"] <= 0 and rng.random() < fault_rate:
                schedule["kind"] = str(rng.choice(["nan", "inf", "stale", "device"]))
                schedule["left"] = int(rng.integers(1, 9))
            if schedule["left"] <= 0:
                return meas
            schedule["left"] -= 1
            kind = schedule["kind"]
            if kind == "stale":
                return replace(meas, t=meas.t - 0.05)
            if kind == "device":
                return replace(meas, status=DeviceStatus.FAULT)
            slot = str(rng.choice(["q_a", "q_p", "tau_a", "pad_forces"]))
            value = np.nan if kind == "nan" else np.inf
            return replace(meas, **{slot: np.full_like(getattr(meas, slot), value)})

        device.read = faulty_read  # type: ignore[method-assign]
        steps = round(seconds / run.dt)
        per_segment = max(1, round(segment / run.dt))
        unreacted = out_of_limits = safe_states = rearms = events = 0
        compute = np.full(steps, 0.0)  # pages committed now, not during the run
        gc_watch = _GcWatch()
        gc.callbacks.append(gc_watch)
        if trace:
            tracemalloc.start()
        controller.start()
        warm = min(steps // 10, round(10.0 / run.dt))
        rss0, traced0 = _rss_mb(), float("nan")
        t0 = time.perf_counter()
        try:
            for k in range(steps):
                if k == warm:
                    rss0 = _rss_mb()
                    traced0 = tracemalloc.get_traced_memory()[0] / 2**20 if trace else \
                        float("nan")
                if k % per_segment == 0:  # a new user: random passive stiffness
                    sim.finger = replace(sim.finger, stiffness=rng.uniform(
                        0.02, 0.6, sim.finger.stiffness.shape))
                was_safe = safety.mode is SafetyMode.SAFE
                injecting = schedule["left"] > 0
                record = controller.step()
                injected += injecting
                compute[k] = record.compute_time
                value = record.command.value
                if not (np.isfinite(value).all() and np.all(np.abs(value) <= limit + 1e-9)):
                    out_of_limits += 1
                if was_safe and (record.command.enable or np.any(value != 0.0)):
                    out_of_limits += 1
                if injecting and not record.faults and not was_safe:
                    unreacted += 1
                events += len(safety.events)
                safety.events.clear()
                if record.mode is SafetyMode.SAFE:
                    safe_states += not was_safe
                    if schedule["left"] <= 0 and rng.random() < 0.02:
                        controller.start()  # re-arm: the handshake and the ramp again
                        rearms += 1
        finally:
            gc.callbacks.remove(gc_watch)
            wall = time.perf_counter() - t0
            traced1 = tracemalloc.get_traced_memory()[0] / 2**20 if trace else float("nan")
            if trace:
                tracemalloc.stop()
    return SoakReport(
        simulated_s=steps * run.dt, wall_s=wall, steps=steps, injected_faults=injected,
        unreacted_faults=unreacted, commands_out_of_limits=out_of_limits,
        safe_states=safe_states, rearms=rearms, events=events, rss_start_mb=rss0,
        rss_end_mb=_rss_mb(), traced_start_mb=traced0, traced_end_mb=traced1,
        step_max_us=float(compute.max()) * 1e6,
        step_p99_us=float(np.percentile(compute, 99)) * 1e6,
        gc_pause_max_ms=gc_watch.longest * 1e3,
    )
