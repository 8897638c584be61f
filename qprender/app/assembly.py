"""Assemble what a configuration describes: the simulator, the device (simulated, or on a
CAN bus with or without the in-process emulator) and the controller. Shared by ``qprender
run``, the benchmarks and the study."""

from __future__ import annotations

from contextlib import ExitStack
from typing import Any

import numpy as np

from ..can.calibration import load_calibration
from ..can.device import CanDevice, open_bus
from ..can.emulator import Emulator
from ..can.protocol import Protocol
from ..control import Controller, ForceLoop, SafetyFilter, SafetyLimits
from ..device import CommandMode, Device
from ..render import Renderer
from ..sim import FingerModel, Simulator, relaxed
from .config import CanDeviceConfig, EmulatorConfig, Run, SimDeviceConfig, SimulationConfig


def build_simulator(run: Run, seed: int | None = None,
                    spec: SimulationConfig | EmulatorConfig | None = None,
                    relaxed_user: bool = False) -> Simulator:
    """The simulated device of a ``kind: sim`` configuration (or of its emulator). With
    ``relaxed_user`` the simulated user does nothing (calibration asks them to relax)."""
    if spec is None:
        assert isinstance(run.spec.device, SimulationConfig)
        spec = run.spec.device
    kin = run.device.kinematics
    lo, hi = kin.x_range
    n = kin.n
    rest = None if spec.finger.rest_deg is None else np.radians(np.resize(spec.finger.rest_deg,
                                                                          n))
    finger = FingerModel.default(n, lo, hi, rest)
    finger = FingerModel(np.resize(np.asarray(spec.finger.stiffness, dtype=float), n),
                         np.resize(np.asarray(spec.finger.damping, dtype=float), n),
                         finger.rest, lo, hi)
    x_init = None if spec.initial_pose_deg is None else np.radians(
        np.resize(spec.initial_pose_deg, n))
    offsets = dict(spec.sensor_offsets) if isinstance(spec, EmulatorConfig) else None
    return Simulator(run.device, actuator=spec.actuator, finger=finger,
                     user=relaxed if relaxed_user else run.scenario.user_torque, dt=run.dt,
                     substeps=spec.substeps,
                     seed=spec.seed if seed is None else seed, x_init=x_init,
                     sensor_offsets=offsets)  # type: ignore[arg-type]


def _mode(run: Run) -> CommandMode:
    return CommandMode.FORCE if run.device.actuator.kind == "force_source" else CommandMode.PWM


def build_device(run: Run, seed: int | None, stack: ExitStack,
                 skip_calibration: bool = False,
                 relaxed_user: bool = False) -> tuple[Device, Simulator | None]:
    """Open the configured device; ``stack`` closes it (a CAN device sends its final
    disable frame before its bus, and the emulator's, are shut down). Returns the device
    and the simulator behind it (the device itself, the emulator's, or ``None`` for real
    hardware)."""
    spec = run.spec.device
    if isinstance(spec, SimDeviceConfig):
        sim = build_simulator(run, seed)
        stack.enter_context(sim)
        return sim, sim
    assert isinstance(spec, CanDeviceConfig) and run.dbc is not None
    protocol = Protocol(run.dbc, nodes=run.device.kinematics.m)
    # a real device must be calibrated for this very description; the emulator may be
    calibration = load_calibration(run.device, required=spec.emulator is None and
                                   not skip_calibration, path=run.calibration_file)
    if not spec.in_process:  # real hardware, or the emulator in a process of its own
        host_bus = open_bus(spec.interface, spec.channel, spec.bitrate, **spec.options)
        mode = _mode(run) if spec.emulator is None else (
            CommandMode.FORCE if spec.emulator.actuator == "force_source" else CommandMode.PWM)
        device = CanDevice(run.device.kinematics, protocol, host_bus, mode,
                           run.device.actuator.force_limit_N, spec.timeout,
                           spec.heartbeat_period, calibration=calibration)
        stack.enter_context(device)
        return device, None  # armed by the controller right before the loop
    assert spec.emulator is not None
    sim = build_simulator(run, seed, spec.emulator, relaxed_user)
    device_bus = open_bus(spec.interface, spec.channel, spec.bitrate)
    stack.callback(device_bus.shutdown)
    emulator = Emulator(device_bus, protocol, sim, spec.emulator.heartbeat_timeout,
                        spec.heartbeat_period)
    host_bus = open_bus(spec.interface, spec.channel, spec.bitrate)
    mode = CommandMode.FORCE if sim.actuator == "force_source" else CommandMode.PWM
    device = CanDevice(run.device.kinematics, protocol, host_bus, mode, sim.force_limit,
                       spec.timeout, spec.heartbeat_period, clock=lambda: sim.t,
                       after_write=emulator.step, calibration=calibration)
    stack.enter_context(device)
    return device, sim  # armed by the controller right before the loop (the handshake)


def build_controller(run: Run, device: Device, sim: Simulator | None) -> Controller:
    """The controller of a configuration on an opened device."""
    s = run.spec.safety
    limits = SafetyLimits(s.max_force_N, s.max_slew_N_per_s, s.engage_time, s.hold_periods,
                          s.max_deadline_misses, s.stale_after, s.fault_window,
                          s.max_window_faults, s.max_window_misses)
    settings: dict[str, Any] = dict(run.spec.solver.settings)
    renderer = Renderer(run.strategy, run.constraints, solver=run.solver, **settings)
    fl = run.spec.control.force_loop
    max_speed = sim.max_speed if sim is not None else run.device.actuator.max_speed_m_s
    force_loop = ForceLoop(fl.kp, fl.ki, max_speed, device.m) \
        if device.command_mode is CommandMode.PWM else None
    return Controller(device, renderer, run.scenario, run.dt,
                      SafetyFilter(limits, device.m, run.dt), force_loop)
