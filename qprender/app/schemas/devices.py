"""The device section of a run configuration: one schema per device kind, each opening
its device.

``device.kind`` names an entry of `qprender.registry.DEVICES`: ``sim`` (the
simulated finger or hand) and ``can`` (the exoskeleton on a CAN bus, with or without the
emulator), plus any plugin's. A device schema subclasses
[`DeviceSchema`][qprender.app.config.DeviceSchema], declares ``kind: Literal["its_kind"]`` and the
fields its section may hold, and implements ``open``; it may add configuration-time checks
in ``check`` (see docs/plugins.md).
"""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from ...can.calibration import load_calibration
from ...can.device import CanDevice, open_bus
from ...can.emulator import Emulator
from ...can.protocol import Protocol
from ...can.recording import RecordedBus, check_can_log
from ...device import CommandMode, Device
from ...device_description import DeviceDescription, StrictModel
from ...errors import ConfigurationError, DeviceError
from ...registry import Registry
from ...sim import FingerModel, Simulator, relaxed
from .base import MAX_FORCE, Angle, DeviceSchema, JointDamping, JointStiffness, default_of

if TYPE_CHECKING:
    from ..config import Run, RunConfig


class FingerModelSchema(StrictModel):
    """The simulated finger (per joint; a single value applies to every joint)."""

    stiffness: JointStiffness | list[JointStiffness] = default_of(FingerModel.default,
                                                                   "stiffness")
    damping: JointDamping | list[JointDamping] = default_of(FingerModel.default, "damping")
    rest_deg: list[Angle] | None = None


class SimulationSchema(StrictModel):
    """The simulated device and finger (used by ``kind: sim`` and by the emulator)."""

    actuator: Literal["force_source", "geared"] = default_of(Simulator, "actuator")
    substeps: Annotated[int, Field(ge=1, le=100)] = default_of(Simulator, "substeps")
    seed: int = default_of(Simulator, "seed")
    finger: FingerModelSchema = FingerModelSchema()
    initial_pose_deg: list[Angle] | None = None
    #: what `simulator()` builds (a device plugin may give a subclass)
    simulator_class: ClassVar[type[Simulator]] = Simulator

    def simulator(self, run: Run, seed: int | None = None,
                  relaxed_user: bool = False) -> Simulator:
        """The simulated device of ``run`` (the device itself, or the emulator's). With
        ``relaxed_user`` the simulated user does nothing (calibration asks them to relax);
        ``seed`` replaces this section's."""
        kin = run.device.kinematics
        lo, hi = kin.x_range
        n = kin.n
        rest = None if self.finger.rest_deg is None else np.radians(
            np.resize(self.finger.rest_deg, n))
        finger = FingerModel.default(n, lo, hi, rest)
        finger = FingerModel(np.resize(np.asarray(self.finger.stiffness, dtype=float), n),
                             np.resize(np.asarray(self.finger.damping, dtype=float), n),
                             finger.rest, lo, hi)
        x_init = None if self.initial_pose_deg is None else np.radians(
            np.resize(self.initial_pose_deg, n))
        return self.simulator_class(
            run.device, actuator=self.actuator, finger=finger,
            user=relaxed if relaxed_user else run.scenario.user(), dt=run.dt,
            substeps=self.substeps, seed=self.seed if seed is None else seed, x_init=x_init,
            sensor_offsets=self.offsets())

    def offsets(self) -> dict[str, Any] | None:
        """Sensor offsets the simulator adds (only the emulator has them)."""
        return None


class SimulatorSchema(SimulationSchema, DeviceSchema):
    """The simulated device (the default: runs anywhere, in lockstep or paced)."""

    kind: Literal["sim"]

    def open(self, run: Run, seed: int | None, stack: ExitStack, *,
             skip_calibration: bool = False,
             relaxed_user: bool = False) -> tuple[Device, Simulator | None]:
        sim = self.simulator(run, seed, relaxed_user)
        stack.enter_context(sim)
        return sim, sim


class EmulatorSchema(SimulationSchema):
    """The device emulator: in-process on ``interface: virtual`` (tests and demos), or the
    device side of a two-process bench (``qprender emulate``)."""

    heartbeat_timeout: Annotated[float, Field(gt=0, le=0.5)] = default_of(Emulator,
                                                                          "heartbeat_timeout")
    #: biases [m, N, rad, N]
    sensor_offsets: dict[Literal["stroke", "force", "pot", "fsr"],
                         list[Annotated[float, Field(ge=-MAX_FORCE, le=MAX_FORCE)]]] = Field(
        default_factory=dict)

    def offsets(self) -> dict[str, Any] | None:
        return {str(name): values for name, values in self.sensor_offsets.items()}


def command_mode(actuator: str) -> CommandMode:
    """How an actuator is commanded: a force source takes force, a geared motor PWM."""
    return CommandMode.FORCE if actuator == "force_source" else CommandMode.PWM


class CanDeviceSchema(DeviceSchema):
    """The exoskeleton on a CAN bus. ``interface``, ``channel`` and ``bitrate`` have no
    defaults and are never taken from the environment or ~/.canrc; ``options`` go to the
    python-can interface as they are (e.g. ``sleep_after_open: 0`` for ``slcan``).

    With an ``emulator`` section on ``interface: virtual``, ``qprender run`` steps the
    emulator in-process, in lockstep. On any other interface the emulator runs in a process
    of its own (``qprender emulate``) and ``run`` is the host alone, as with real hardware.
    """

    kind: Literal["can"]
    dbc: str | None = None
    interface: str
    channel: str
    bitrate: Annotated[int, Field(gt=0)]
    options: dict[str, str | int | float | bool] = Field(default_factory=dict)
    timeout: Annotated[float, Field(gt=0, le=0.05)] = default_of(CanDevice, "timeout")
    heartbeat_period: Annotated[float, Field(gt=0, le=0.025)] = default_of(CanDevice,
                                                                           "heartbeat_period")
    #: the calibration file (relative to this config); default: beside the description
    calibration: str | None = None
    #: a file for every CAN frame the host sends and receives (relative to this config;
    #: python-can's formats by suffix: .blf, .asc, .log, .csv, .trc, .mf4); default: none
    can_log: str | None = None
    emulator: EmulatorSchema | None = None

    @property
    def in_process(self) -> bool:
        """The emulator runs in this process, in lockstep (``interface: virtual``)."""
        return self.emulator is not None and self.interface == "virtual"

    def message_database(self, config: Path, device: DeviceDescription) -> Path:
        """``dbc`` relative to the config, else the ``can.dbc`` beside the description.

        Raises:
            ConfigurationError: the file is not there, or the protocol cannot use it (a
                message missing, a layout the codec cannot compile, identity messages of
                another layout).
        """
        dbc = (config.parent / self.dbc).resolve() if self.dbc else \
            device.path.parent / "can.dbc"
        if not dbc.is_file():
            raise ConfigurationError("device.dbc", f"message database not found: {dbc}")
        try:  # read now: a database the protocol cannot use is a config error, at load
            Protocol(dbc, nodes=device.kinematics.m)
        except (ValueError, OSError) as exc:
            raise ConfigurationError("device.dbc", str(exc)) from None
        except Exception as exc:  # cantools' own parse errors
            raise ConfigurationError("device.dbc", f"{dbc}: not a readable message database "
                                     f"({type(exc).__name__}: {exc})") from None
        return dbc

    def calibration_file(self, config: Path) -> Path | None:
        return (config.parent / self.calibration).resolve() if self.calibration else None

    def can_log_file(self, config: Path) -> Path | None:
        """``can_log`` relative to the config (``None``: no frames recorded)."""
        return (config.parent / self.can_log).resolve() if self.can_log else None

    def check(self, spec: RunConfig, device: DeviceDescription, config: Path) -> None:
        """A real device needs the renderer's own actuator limit; the host's heartbeat
        must come well within the firmware's timeout; a virtual bus needs the emulator
        (nothing else can answer on it)."""
        saturation = [c for c in spec.constraints if c.name == "actuator_saturation"]
        if self.emulator is None and not saturation:
            raise ConfigurationError("constraints", "a real device needs an "
                                     "actuator_saturation constraint (the renderer's own "
                                     "limit, checked on every answer)")
        if self.emulator is not None and \
                self.heartbeat_period >= self.emulator.heartbeat_timeout / 2:
            raise ConfigurationError("device.heartbeat_period", f"{self.heartbeat_period:g} "
                                     "s must be under half the firmware's heartbeat timeout "
                                     f"({self.emulator.heartbeat_timeout:g} s)",
                                     self.heartbeat_period)
        self.message_database(config, device)
        can_log = self.can_log_file(config)
        if can_log is not None:
            try:
                check_can_log(can_log)
            except ValueError as exc:
                raise ConfigurationError("device.can_log", str(exc), self.can_log) from None
        if self.interface == "virtual" and self.emulator is None:
            raise ConfigurationError("device.emulator", "interface: virtual is in-process "
                                     "only: it needs an emulator section (nothing else can "
                                     "answer on it)")

    def open(self, run: Run, seed: int | None, stack: ExitStack, *,
             skip_calibration: bool = False,
             relaxed_user: bool = False) -> tuple[Device, Simulator | None]:
        """The CAN device (armed by the controller right before the loop: the handshake);
        ``stack`` closes it, sending its final disable frame before its bus, and the
        emulator's, are shut down. The simulator is the in-process emulator's, or ``None``
        for real hardware and for an emulator in a process of its own."""
        assert run.dbc is not None
        protocol = Protocol(run.dbc, nodes=run.device.kinematics.m)
        # a real device must be calibrated for this very description; the emulator may be
        calibration = load_calibration(run.device, required=self.emulator is None and
                                       not skip_calibration, path=run.calibration_file)
        can_log = self.can_log_file(run.path)
        if not self.in_process:  # real hardware, or the emulator in a process of its own
            host_bus = open_bus(self.interface, self.channel, self.bitrate, **self.options)
            host_bus = _recorded(host_bus, can_log)
            actuator = run.device.actuator.kind if self.emulator is None else \
                self.emulator.actuator
            device = CanDevice(run.device.kinematics, protocol, host_bus,
                               command_mode(actuator), run.device.actuator.force_limit_N,
                               self.timeout, self.heartbeat_period, calibration=calibration)
            stack.enter_context(device)
            return device, None
        assert self.emulator is not None
        sim = self.emulator.simulator(run, seed, relaxed_user)
        device_bus = open_bus(self.interface, self.channel, self.bitrate)
        stack.callback(device_bus.shutdown)
        emulator = Emulator(device_bus, protocol, sim, self.emulator.heartbeat_timeout,
                            self.heartbeat_period)
        host_bus = open_bus(self.interface, self.channel, self.bitrate)
        host_bus = _recorded(host_bus, can_log)
        device = CanDevice(run.device.kinematics, protocol, host_bus,
                           command_mode(sim.actuator), sim.force_limit, self.timeout,
                           self.heartbeat_period, clock=lambda: sim.t,
                           after_write=emulator.step, calibration=calibration)
        stack.enter_context(device)
        return device, sim


def _recorded(bus: Any, can_log: Path | None) -> Any:
    """``bus``, recorded to ``can_log`` when there is one; shut down if that fails.

    Raises:
        DeviceError: the file cannot be written.
    """
    if can_log is None:
        return bus
    try:
        return RecordedBus(bus, can_log)
    except OSError as exc:
        bus.shutdown()
        raise DeviceError(f"device.can_log: cannot write {can_log}: "
                          f"{exc.strerror or exc}") from None


DEVICES = Registry("device", "qprender.devices", {
    "sim": f"{__name__}:SimulatorSchema",
    "can": f"{__name__}:CanDeviceSchema",
}, field="device.kind")
