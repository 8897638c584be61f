"""One control step (DESIGN §5): measurement → kinematics → scenario target → stiffness
estimate → Renderer.step → safety filter → force loop (PWM devices) → command.

Faults found on the way (NaN or stale measurements, a failed closure solve, a renderer
fallback, deadline misses, a device fault) are handed to the :class:`SafetyFilter`, which
decides what reaches the device. Nothing here raises for numeric trouble.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..device import Command, CommandMode, Device, DeviceStatus, Measurement
from ..errors import KinematicsError
from ..render import Renderer
from ..scenarios.base import Scenario
from ..state import FloatArray, Proxy, RenderState, Status
from ..strategies import OperationalSpace
from .force_loop import ForceLoop
from .safety import Fault, Mode, SafetyFilter, SafetyLimits


@dataclass
class StepRecord:
    """What one control step saw and did.

    Attributes:
        t: the measurement's timestamp [s]. x: reconstructed pose [rad] (NaN when
        unavailable). x_d: target pose [rad]. proxy: the renderer's result (``None`` when
        the step did not render). force: the filtered force set-point [N]. command: what
        was sent. faults: faults seen this step. mode: the safety filter's mode.
        tau_sensed: actuator force sensors [N]. q_a: sensed actuator stroke [m].
        compute_time: read → render → filter, up to the write [s] (a simulated device's
        physics runs inside ``write`` and is not counted).
        measurement: the measurement the step read (input joints, pad forces).
    """

    t: float
    x: FloatArray
    x_d: FloatArray
    proxy: Proxy | None
    force: FloatArray
    command: Command
    faults: frozenset[Fault]
    mode: Mode
    tau_sensed: FloatArray
    q_a: FloatArray
    compute_time: float = 0.0
    measurement: Measurement | None = None


@dataclass
class Controller:
    """The control loop's step, over the device interface only.

    Args:
        device: any :class:`~qprender.device.Device`.
        renderer: the :class:`~qprender.Renderer`.
        scenario: gives the target pose.
        safety: the :class:`SafetyFilter` (default: limits from the device's force limit).
        dt: control period [s].
        force_loop: the PI loop, required for PWM devices.
        estimator: a K_st estimator with ``update(x, gamma)`` (fed the sensed device torque);
            by default the renderer's own, when its strategy estimates K_st online.
    """

    device: Device
    renderer: Renderer
    scenario: Scenario
    dt: float
    safety: SafetyFilter | None = None
    force_loop: ForceLoop | None = None
    estimator: Any = None
    records: list[StepRecord] = field(default_factory=list)
    _previous: Measurement | None = None
    _x: FloatArray | None = None

    def __post_init__(self) -> None:
        kin = self.device.kinematics
        if self.safety is None:
            limit = float(getattr(self.device, "force_limit", 1e3))
            self.safety = SafetyFilter(SafetyLimits(max_force=limit), kin.m, self.dt)
        if self.device.command_mode is CommandMode.PWM and self.force_loop is None:
            raise ValueError("a PWM device needs a ForceLoop")
        if self.estimator is None and isinstance(self.renderer.strategy, OperationalSpace):
            self.estimator = self.renderer.strategy.estimator
        self.scenario.reset()

    def step(self, now: float | None = None, deadline_misses: int = 0) -> StepRecord:
        """One period. ``now`` is the device's clock [s] (default: the measurement's own
        timestamp, so a simulated device, whose time is simulated, is never stale);
        ``deadline_misses`` the current run of consecutive missed deadlines."""
        start = time.perf_counter()
        assert self.safety is not None
        kin, m = self.device.kinematics, self.device.kinematics.m
        meas = self.device.read()
        faults: set[Fault] = set()
        if not meas.is_finite():
            faults.add(Fault.NON_FINITE_MEASUREMENT)
        if meas.status & DeviceStatus.FAULT:
            faults.add(Fault.DEVICE_FAULT)
        clock = meas.t if now is None else now
        prev = self._previous
        if (meas.status & DeviceStatus.STALE
                or clock - meas.t > self.safety.limits.stale_after
                or (prev is not None and meas.t <= prev.t)):
            faults.add(Fault.STALE_MEASUREMENT)
        if deadline_misses >= self.safety.limits.max_deadline_misses:
            faults.add(Fault.DEADLINE_MISSES)
        x = np.full(kin.n, np.nan)
        x_d = np.full(kin.n, np.nan)
        proxy: Proxy | None = None
        desired = np.full(m, np.nan)
        if not faults & {Fault.NON_FINITE_MEASUREMENT, Fault.STALE_MEASUREMENT}:
            try:
                x = kin.forward(meas.q, self._x)
                J = kin.jacobian(meas.q, x)
            except KinematicsError:
                faults.add(Fault.KINEMATICS)
            else:
                qdot_a = np.zeros(m) if prev is None else (meas.q_a - prev.q_a) / self.dt
                state = RenderState(x, J[:, :m], J[:, m:], qdot_a=qdot_a, dt=self.dt)
                x_d = np.asarray(self.scenario.target(meas.t, x), dtype=np.float64)
                if self.estimator is not None:
                    self.estimator.update(x, state.rendered_torque(meas.tau_a))
                proxy = self.renderer.step(state, x_d)
                if not proxy.status.is_solver_answer:
                    faults.add(Fault.SOLVER_FALLBACK)
                desired = proxy.tau_a
                self._x = x
        out = self.safety.filter(meas.t, desired, frozenset(faults))
        command = self._command(out.force, out.enable, out.mode, meas)
        compute = time.perf_counter() - start  # the controller's own work, before the write
        self.device.write(command)
        if not faults & {Fault.NON_FINITE_MEASUREMENT, Fault.STALE_MEASUREMENT}:
            self._previous = meas
        record = StepRecord(meas.t, x, x_d, proxy, out.force, command, frozenset(faults),
                            out.mode, meas.tau_a, meas.q_a, compute, meas)
        self.records.append(record)
        return record

    def _command(self, force: FloatArray, enable: bool, mode: Mode,
                 meas: Measurement) -> Command:
        dev = self.device
        if dev.command_mode is CommandMode.FORCE:
            return Command(CommandMode.FORCE, force, enable)
        assert self.force_loop is not None
        if mode is Mode.SAFE or not enable:
            self.force_loop.reset()
            return Command(CommandMode.PWM, np.zeros(dev.m), False)
        return Command(CommandMode.PWM, self.force_loop.update(force, meas.tau_a, self.dt),
                       enable)


def run(device: Device, renderer: Renderer, scenario: Scenario, steps: int, dt: float,
        force_loop: ForceLoop | None = None, safety: SafetyFilter | None = None,
        estimator: Any = None) -> list[StepRecord]:
    """``steps`` control steps on a simulated clock (as fast as the machine goes)."""
    controller = Controller(device, renderer, scenario, dt, safety, force_loop, estimator)
    for _ in range(steps):
        controller.step()
    return controller.records


def delivered_energy(records: list[StepRecord]) -> float:
    """Work of the actuators on the finger over a run [J]: Σ force_k · (q_a,k+1 − q_a,k), from
    the filtered force set-points and the sensed stroke."""
    total = 0.0
    for a, b in itertools.pairwise(records):
        if np.isfinite(b.q_a).all() and np.isfinite(a.q_a).all():
            total += float(a.force @ (b.q_a - a.q_a))
    return total


def status_counts(records: list[StepRecord]) -> dict[Status, int]:
    """How many steps ended in each renderer status."""
    out: dict[Status, int] = {}
    for r in records:
        if r.proxy is not None:
            out[r.proxy.status] = out.get(r.proxy.status, 0) + 1
    return out
