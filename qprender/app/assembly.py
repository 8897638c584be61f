"""Assemble what a configuration describes: the device (opened by its kind's schema,
[`qprender.app.schemas.devices`][qprender.app.schemas.devices]) and the controller. Shared by
``qprender run``, the benchmarks
and the study."""

from __future__ import annotations

from contextlib import ExitStack
from typing import Any

from ..control import Controller, SafetyFilter
from ..device import CommandMode, Device
from ..render import Renderer
from ..sim import Simulator
from .config import Run


def build_device(run: Run, seed: int | None, stack: ExitStack,
                 skip_calibration: bool = False,
                 relaxed_user: bool = False) -> tuple[Device, Simulator | None]:
    """Open the configured device with its kind's schema
    ([`open()`][qprender.app.config.DeviceSchema.open]); ``stack`` closes it. Returns the
    device and the simulator behind it (the device itself, the in-process emulator's, or
    ``None`` for real hardware)."""
    return run.spec.device.open(run, seed, stack, skip_calibration=skip_calibration,
                                relaxed_user=relaxed_user)


def build_controller(run: Run, device: Device, sim: Simulator | None) -> Controller:
    """The controller of a configuration on an opened device."""
    limits = run.spec.safety.build()
    settings: dict[str, Any] = dict(run.spec.solver.settings)
    renderer = Renderer(run.strategy, run.constraints, solver=run.solver, **settings)
    max_speed = sim.max_speed if sim is not None else run.device.actuator.max_speed_m_s
    force_loop = run.spec.control.force_loop.build(max_speed, device.m) \
        if device.command_mode is CommandMode.PWM else None
    return Controller(device, renderer, run.scenario, run.dt,
                      SafetyFilter(limits, device.m, run.dt), force_loop)
