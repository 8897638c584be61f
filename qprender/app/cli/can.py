"""``qprender emulate`` and ``calibrate``: the device side of a two-process CAN bench, and
the calibration of a CAN device."""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from ...can.calibration import CalibrationError
from ...can.calibration import calibrate as calibrate_device
from ...can.device import CanDevice, open_bus
from ...can.emulator import Emulator, serve
from ...can.protocol import Protocol
from ...can.recording import RecordedBus, check_can_log
from ...can.slcan_peer import PseudoTerminal, SlcanPeer
from ...control import MonotonicClock
from ...control.scheduling import SchedulingError, scheduled
from ...control.signals import StopSignals
from ...errors import QPRenderError
from ...outputs import write_text
from ...resources import config_name, devices_dir
from ...sim import holding
from ..assembly import build_device
from ..schemas.devices import CanDeviceSchema
from .common import (
    Bitrate,
    BusKwargs,
    CanLog,
    Channel,
    Force,
    Interface,
    PythonCanConfig,
    app,
    bus_options,
    checked_can_log,
    checked_duration,
    console,
    fail,
    load_run,
    output_file,
)


@app.command()
def emulate(
    config: Annotated[Path, typer.Argument(help="a CAN run configuration (device.kind: can) "
                                               "with an emulator section, or a shipped "
                                               "one's name")],
    duration: Annotated[float | None, typer.Option(help="stop after this long [s] "
                                                         "(default: until Ctrl-C)")] = None,
    report: Annotated[Path | None, typer.Option(help="write what the firmware saw as JSON "
                                                     "when it stops")] = None,
    interface: Interface = None,
    channel: Channel = None,
    bitrate: Bitrate = None,
    bus_kwargs: BusKwargs = None,
    python_can_config: PythonCanConfig = False,
    can_log: Annotated[Path | None, typer.Option(
        "--can-log", rich_help_panel="CAN bus",
        help="write every CAN frame the emulator sends and receives (.blf, .asc, .log, "
             ".csv, .trc, .mf4; device.can_log is the host's)")] = None,
    force: Force = False,
) -> None:
    """Run the device emulator (the simulated finger behind the CAN protocol) in this
    process, on its own clock, paced at the control rate (placed by the config's
    control.cpu and control.realtime_priority, as the host is): the device side of a
    two-process bench. With interface slcan it serves a pseudo-terminal at the config's
    channel, as a USB-CAN adapter would; `qprender run` on the same config is the host."""
    import json
    import time

    checked_duration(duration)
    cfg = load_run(config, bus_options(interface, channel, bitrate, bus_kwargs,
                                       python_can_config, None))
    if can_log is not None:
        try:
            check_can_log(can_log)
        except ValueError as exc:
            raise fail(2, f"--can-log: {exc}") from None
        output_file(can_log, "--can-log", force)
    spec = cfg.spec.device
    if not isinstance(spec, CanDeviceSchema) or spec.emulator is None or cfg.dbc is None:
        raise fail(2, f"{cfg.path}: device: emulate needs device.kind: can with an "
                       "emulator section")
    if spec.interface == "virtual" and duration is None:
        raise fail(2, f"{cfg.path}: device.interface: virtual is in-process only; a bench "
                       "needs slcan (a pseudo-terminal) or a real adapter")
    sim = spec.emulator.simulator(cfg)
    stack = ExitStack()
    try:
        if spec.interface == "slcan":
            pty = stack.enter_context(PseudoTerminal(spec.channel))
            bus: Any = SlcanPeer(pty.master)
            where = f"slcan on {spec.channel} -> {pty.path}"
        else:
            bus = open_bus(spec.interface, spec.channel, spec.bitrate, **spec.options)
            where = f"{spec.interface}:{spec.channel}"
        if can_log is not None:
            bus = RecordedBus(bus, can_log)
    except (QPRenderError, OSError) as exc:
        stack.close()
        raise fail(1, f"cannot open the bus: {exc}") from None
    stack.callback(bus.shutdown)
    clock = MonotonicClock()
    emulator = Emulator(bus, Protocol(cfg.dbc, nodes=cfg.device.kinematics.m), sim,
                        spec.emulator.heartbeat_timeout, spec.heartbeat_period,
                        clock=clock.now)
    console.print(f"emulating {cfg.device.name} on {where} at {spec.bitrate} bit/s, "
                  f"{1 / cfg.dt:g} Hz (Ctrl-C to stop)", highlight=False)
    start = emulator.started
    control = cfg.spec.control
    try:
        # the firmware's loop is placed as the host's is (control.cpu, realtime_priority)
        with stack, StopSignals(late="ignore") as signals, \
                scheduled(control.cpu, control.realtime_priority, True) as placed:
            if placed:
                console.print(", ".join(placed), highlight=False)
            serve(emulator, cfg.dt, clock, duration, stop=signals.requested)
    except SchedulingError as exc:
        raise fail(2, f"{cfg.path}: {exc}") from None
    trace, k = emulator.trace, emulator.periods
    if report is not None:
        def rel(t: float | None) -> float | None:
            return None if t is None else t - start

        final = trace.last
        write_text(report, json.dumps({  # whole or not at all: the host reads it
            "periods": k, "frames_rejected": emulator.frames_rejected,
            "dropped": int(getattr(bus, "dropped", 0)),
            "commands": trace.commands, "enabled": trace.enabled,
            "first_enabled_at": rel(trace.first_enabled_at), "max_abs_command": trace.max_abs,
            "last_command": None if final is None else {
                "t": rel(final[0]), "node": final[1], "enable": final[2], "value": final[3]},
            "last_heartbeat": rel(emulator.last_heartbeat),
            "faults": [{"t": rel(t), "node": n, "code": c} for t, n, c in trace.fault_times],
            "early": trace.early, "wall": time.monotonic() - start,
        }))
    last = trace.last
    after_final = last is not None and not last[2]  # the host's last command disabled it

    def describe(t: float, node: int, code: str) -> str:
        when = f"{t - start:.3f} s"
        if code == "never_armed":
            return f"node {node}: never_armed at {when} (no host yet)"
        if code == "host_heartbeat_timeout" and after_final and last is not None \
                and t >= last[0]:
            return f"node {node}: host_heartbeat_timeout at {when} (after the host's final " \
                   "disable frame)"
        return f"node {node}: {code} at {when}"

    faults = ", ".join(describe(t, n, c) for t, n, c in trace.fault_times)
    console.print(f"{k} periods, {emulator.frames_rejected} frames rejected, faults: "
                  f"{faults or 'none'}", highlight=False)


@app.command()
def calibrate(
    config: Annotated[Path, typer.Argument(help="a CAN run configuration (device.kind: can), "
                                               "or a shipped one's name")],
    samples: Annotated[int, typer.Option(help="readings per phase")] = 200,
    yes: Annotated[bool, typer.Option("--yes", help="do not wait for the user")] = False,
    out: Annotated[Path | None, typer.Option(
        help="where to write it (default: the config's `device.calibration`, else beside "
             "the device description)")] = None,
    force: Annotated[bool, typer.Option("--force", help="replace a calibration file "
                                                         "(or --can-log file) already "
                                                         "there")] = False,
    interface: Interface = None,
    channel: Channel = None,
    bitrate: Bitrate = None,
    bus_kwargs: BusKwargs = None,
    python_can_config: PythonCanConfig = False,
    can_log: CanLog = None,
) -> None:
    """Tare the force sensor and the pads (finger relaxed, actuator disabled), zero the
    potentiometer at the reference pose, check the stroke range; write calibration.yaml
    next to the device description."""
    cfg = load_run(config, bus_options(interface, channel, bitrate, bus_kwargs,
                                       python_can_config, can_log))
    checked_can_log(cfg, can_log is not None, force)
    if not isinstance(cfg.spec.device, CanDeviceSchema):
        raise fail(2, f"{cfg.path}: device: calibrate needs device.kind: can")
    if samples < 10:
        raise fail(2, f"--samples: needs at least 10 (got {samples})")
    target = out or cfg.calibration_file
    shipped = devices_dir().resolve()
    beside_config = cfg.spec.device.calibration is None and out is None
    if out is None and target.resolve().is_relative_to(shipped):
        if cfg.path.resolve().is_relative_to(shipped):
            name = config_name(cfg.path)
            raise fail(2, f"{cfg.path} is a shipped configuration: a calibration in the "
                          f"shipped devices would change every run of them. Copy it "
                          f"first (`qprender configs --copy {name}`) and calibrate the "
                          "copy, or write it elsewhere with --out PATH")
        target = cfg.path.parent / "calibration.yaml"  # a copy's: beside the copy
    else:
        beside_config = False
    output_file(target, "--out" if out is not None else "device.calibration", force)

    def hold(message: str) -> None:
        console.print(message, highlight=False)
        if not yes:
            typer.confirm("ready", default=True, abort=True)

    with ExitStack() as stack:
        try:
            device, sim = build_device(cfg, None, stack, skip_calibration=True,
                                       relaxed_user=True)
            if isinstance(device, CanDevice):
                device.calibration = None  # measure raw readings
            device.arm()  # the handshake: a firmware latch from before is cleared
            # an emulated finger's simulated user holds the pose when asked, as a user does
            posed = None if sim is None else (
                lambda pose: setattr(sim, "user", holding(sim.finger, pose)))
            result = calibrate_device(device, cfg.device, samples, hold=hold, posed=posed)
        except CalibrationError as exc:
            raise fail(1, str(exc)) from None
        except QPRenderError as exc:
            raise fail(1, f"calibration failed: {exc}") from None
    try:
        path = result.save(target)
    except OSError as exc:
        raise fail(1, f"cannot write {target}: {exc.strerror}") from None
    console.print(f"force offset {result.force_offset.round(4).tolist()} N, potentiometer "
                  f"offset {np.degrees(result.passive_offset).round(3).tolist()} deg, pad "
                  f"offsets {result.pad_offset.round(4).tolist()} N", highlight=False)
    console.print(f"wrote {path}", highlight=False, soft_wrap=True)  # a path is never broken
    if path.resolve() != cfg.calibration_file.resolve():
        named = path.name if beside_config else path  # relative to the config, as read
        console.print(f"to use it, set `device.calibration: {named}` in {cfg.path}",
                      highlight=False, soft_wrap=True)

