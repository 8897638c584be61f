"""Calibration of the real device: sensor offsets, written next to the device description.

``calibrate`` runs with the finger relaxed and the actuators disabled:

1. tare: the mean actuator-force and FSR-pad readings over ``samples`` periods become their
   offsets (the true values are zero with no drive and a relaxed finger);
2. potentiometer zero: the user holds the reference pose (default: the description's
   reference x = 0); the mean passive-joint reading minus the angle the kinematics gives at
   that pose becomes its offset;
3. stroke check: the stroke reading must lie inside the described stroke range.

The result is ``calibration.yaml`` beside ``device.yaml``, with the description's SHA-256:
a run applies it, and refuses a real device whose calibration is missing or was made for a
different (older) description.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import ArrayLike

from ..arrays import FloatArray
from ..device import Command, Device
from ..device_description import DeviceDescription
from ..errors import CalibrationError as CalibrationError  # defined in the one hierarchy, used here
from ..errors import ConfigurationError
from ..outputs import write_text

FILE_NAME = "calibration.yaml"
#: The largest potentiometer offset taken for a mounting offset [rad]; more means the finger
#: was not at the reference pose during calibration.
MAX_PASSIVE_OFFSET = float(np.radians(3.0))




@dataclass(frozen=True)
class Calibration:
    """Sensor offsets per actuator [N, rad] and per pad [N], and what they were made for."""

    force_offset: FloatArray
    passive_offset: FloatArray
    pad_offset: FloatArray
    description_sha256: str
    created: str

    def apply(self, q_p: FloatArray, tau_a: FloatArray, pads: FloatArray
              ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Readings with the offsets removed."""
        return q_p - self.passive_offset, tau_a - self.force_offset, pads - self.pad_offset

    def save(self, path: str | Path) -> Path:
        """Write the calibration to ``path`` as YAML (atomically: a cut write leaves the
        file that was there); returns the path."""
        p = Path(path)
        write_text(p, yaml.safe_dump({
            "description_sha256": self.description_sha256, "created": self.created,
            "force_offset_N": self.force_offset.tolist(),
            "passive_offset_rad": self.passive_offset.tolist(),
            "pad_offset_N": self.pad_offset.tolist(),
        }, sort_keys=False))
        return p


def description_hash(description: DeviceDescription) -> str:
    """SHA-256 of the device description file."""
    return hashlib.sha256(description.path.read_bytes()).hexdigest()


def calibration_path(description: DeviceDescription) -> Path:
    return description.path.parent / FILE_NAME


def load_calibration(description: DeviceDescription, required: bool,
                     path: Path | None = None) -> Calibration | None:
    """The calibration at ``path`` (default: beside the description); ``None`` when absent
    and not required.

    Raises:
        CalibrationError: required and missing, or made for another version of the
            description.
    """
    path = calibration_path(description) if path is None else path
    if not path.is_file():
        if required:
            raise CalibrationError(f"{path}: missing; run `qprender calibrate` first")
        return None
    data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    if data.get("description_sha256") != description_hash(description):
        if required:
            raise CalibrationError(f"{path}: made for another version of {description.path}; "
                                   "calibrate again")
        return None
    try:
        return Calibration(np.asarray(data["force_offset_N"], dtype=np.float64),
                           np.asarray(data["passive_offset_rad"], dtype=np.float64),
                           np.asarray(data["pad_offset_N"], dtype=np.float64),
                           str(data["description_sha256"]), str(data.get("created", "")))
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"{path}: unreadable ({exc})") from None


def calibrate(device: Device, description: DeviceDescription, samples: int = 200,
              reference_pose: ArrayLike | None = None,
              hold: Callable[[str], None] = lambda message: None,
              posed: Callable[[FloatArray], None] | None = None) -> Calibration:
    """Measure the offsets (see the module docstring). ``hold`` is called with the
    instruction for the user before each phase (e.g. a prompt); ``posed`` with the
    reference pose [rad] once the user was asked to hold it, for a simulated user to hold
    it ([`qprender.sim.holding()`][qprender.sim.holding]), as a real user does when told."""
    kin, m = description.kinematics, device.m
    zero = Command.zero(device.command_mode, m, enable=False)

    def collect() -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        rows = []
        for _ in range(samples):
            device.write(zero)
            meas = device.read()
            rows.append(np.concatenate((meas.tau_a, meas.q_p, meas.pad_forces, meas.q_a)))
        a = np.array(rows)
        return a[:, :m], a[:, m:2 * m], a[:, 2 * m:-m], a[:, -m:]

    hold("relax the finger and do not touch the device: the force sensor and the pads are "
         "tared")
    tau, _, pads, _ = collect()
    x_ref = np.zeros(kin.n) if reference_pose is None else np.asarray(reference_pose, float)
    hold(f"hold the finger at the reference pose {np.degrees(x_ref).round(1).tolist()} deg")
    if posed is not None:
        posed(x_ref)
        for _ in range(samples):  # the finger reaches the pose before it is read
            device.write(zero)
            device.read()
    _, q_p, _, stroke = collect()
    q_ref = kin.inverse(x_ref)
    lo, hi = description.actuator.stroke_m.min, description.actuator.stroke_m.max
    if np.any(stroke < lo - 1e-3) or np.any(stroke > hi + 1e-3):
        raise CalibrationError(f"stroke reading {stroke.mean(axis=0)} m is outside the "
                               f"described range [{lo}, {hi}] m")
    if samples < 10:
        raise ConfigurationError("samples", "calibration needs at least 10 samples", samples)
    passive_offset = q_p.mean(axis=0) - q_ref[m:]
    if np.any(np.abs(passive_offset) > MAX_PASSIVE_OFFSET):
        raise CalibrationError(
            f"the passive joint reads {np.degrees(passive_offset).round(2).tolist()} deg "
            "away from the reference pose, more than a mounting offset "
            f"({np.degrees(MAX_PASSIVE_OFFSET):g} deg): was the finger held at "
            f"{np.degrees(x_ref).round(1).tolist()} deg?")
    return Calibration(
        force_offset=tau.mean(axis=0), passive_offset=passive_offset,
        pad_offset=pads.mean(axis=0), description_sha256=description_hash(description),
        created=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    )


