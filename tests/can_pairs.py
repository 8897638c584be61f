"""A host (CanDevice) and its firmware (the in-process Emulator) on one python-can virtual
bus, on the simulator's clock: what the CAN tests share."""

from __future__ import annotations

import dataclasses

import can

import qprender as qr
from qprender.can import Protocol
from qprender.can.device import CanDevice, open_bus
from qprender.can.emulator import Emulator
from qprender.device import CommandMode
from qprender.sim import Simulator

from .helpers import ROOT, command

__all__ = ["DEVICE", "DT", "PROTOCOL", "close", "drain", "driven_pair", "noiseless", "pair"]

DEVICE = qr.load_device(ROOT / "devices" / "index_finger" / "device.yaml")
PROTOCOL = Protocol(ROOT / "devices" / "index_finger" / "can.dbc", nodes=5)
DT = 1e-3


def noiseless() -> qr.DeviceDescription:
    """The device with its sensor noise off (quantisation and ranges kept)."""
    s = DEVICE.sensors
    quiet = {name: getattr(s, name).model_copy(update={"noise_std": 0.0})
             for name in ("stroke_m", "force_N", "fsr_N")}
    quiet["potentiometer"] = s.potentiometer.model_copy(update={"noise_std_deg": 0.0})
    return dataclasses.replace(DEVICE, sensors=s.model_copy(update=quiet))


def pair(name: str, seed: int = 0, actuator: str = "force_source",
         device: qr.DeviceDescription = DEVICE,
         **emulator_kw: float) -> tuple[CanDevice, Emulator, Simulator]:
    sim = Simulator(device, actuator=actuator, seed=seed)  # type: ignore[arg-type]
    device_bus = open_bus("virtual", name, 1_000_000)
    emulator = Emulator(device_bus, PROTOCOL, sim, **emulator_kw)
    host_bus = open_bus("virtual", name, 1_000_000)
    mode = CommandMode.FORCE if actuator == "force_source" else CommandMode.PWM
    host = CanDevice(DEVICE.kinematics, PROTOCOL, host_bus, mode, clock=lambda: sim.t,
                     timeout=0.0025, after_write=emulator.step)
    return host, emulator, sim


def drain(bus: can.BusABC) -> list[can.Message]:
    """Every frame waiting on ``bus``."""
    frames = []
    while (msg := bus.recv(timeout=0.0)) is not None:
        frames.append(msg)
    return frames


def driven_pair(name: str, force: float) -> tuple[CanDevice, Emulator, Simulator, can.BusABC]:
    """A host–emulator pair that has been commanded ``force`` for 5 periods, and a sniffer on
    its bus with those frames already drained."""
    host, emulator, sim = pair(name)
    sniffer = open_bus("virtual", name, 1_000_000)
    for _ in range(5):
        host.write(command("force", [force]))
    drain(sniffer)
    return host, emulator, sim, sniffer


def close(host: CanDevice, emulator: Emulator) -> None:
    host.close()
    emulator.bus.shutdown()
