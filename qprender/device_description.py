"""Device descriptions: ``devices/<device>/device.yaml`` → `DeviceDescription`.

A description holds what does not change between runs: the kinematic model and its
parameters, the actuator's limits and the sensor models (resolution, noise, range). Fields
in a unit other than SI carry the unit in their name (``span_deg``). Errors name the file,
the line and the field (see [`qprender.yamlio`][qprender.yamlio]).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .kinematics import FingerGeometry, Hand, Kinematics, SurrogateFinger
from .kinematics.surrogate_finger import DRAWING
from .resources import devices_dir
from .yamlio import ConfigFileError, validate_file

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]


class StrictModel(BaseModel):
    """Unknown keys are errors; strings are never coerced into numbers or booleans; NaN and
    infinities (YAML's ``.nan``, ``.inf``) are refused everywhere."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class Range(StrictModel):
    """A closed interval [min, max]."""

    min: float
    max: float

    @model_validator(mode="after")
    def _ordered(self) -> Range:
        if not self.min < self.max:
            raise ValueError(f"min must be < max (got min={self.min}, max={self.max})")
        return self


_Two = Annotated[list[float], Field(min_length=2, max_length=2)]
_PositiveTwo = Annotated[list[PositiveFloat], Field(min_length=2, max_length=2)]


def _drawn(name: str) -> Any:
    value = DRAWING[name]
    return list(value) if isinstance(value, tuple) else value


class GeometryFile(StrictModel):
    """[`FingerGeometry`][qprender.kinematics.FingerGeometry] as drawn, in the file [mm, degrees];
    built into SI (`FingerGeometry.from_drawing()`)."""

    # the defaults are written once, in kinematics.surrogate_finger.DRAWING
    L1: PositiveFloat = _drawn("L1")
    L2: PositiveFloat = _drawn("L2")
    A: _Two = _drawn("A")
    crank: PositiveFloat = _drawn("crank")
    rho: _PositiveTwo = _drawn("rho")
    beta_deg: _Two = _drawn("beta_deg")
    h: _PositiveTwo = _drawn("h")
    G: _Two = _drawn("G")
    lever: PositiveFloat = _drawn("lever")
    lever_angle_deg: float = _drawn("lever_angle_deg")
    stroke_offset: PositiveFloat = _drawn("stroke_offset")
    theta_ref_deg: float = _drawn("theta_ref_deg")
    x_lower_deg: _Two = _drawn("x_lower_deg")
    x_upper_deg: _Two = _drawn("x_upper_deg")
    margin_deg: NonNegativeFloat = _drawn("margin_deg")

    def build(self) -> FingerGeometry:
        d: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v
                             for k, v in self.model_dump().items()}
        return FingerGeometry.from_drawing(d)


class SurrogateFingerFile(StrictModel):
    model: Literal["surrogate_finger"]
    geometry: GeometryFile = GeometryFile()

    def build(self) -> Kinematics:
        return SurrogateFinger(self.geometry.build())


class HandFile(StrictModel):
    model: Literal["hand"]
    fingers: Annotated[int, Field(ge=1, le=10)]
    finger: SurrogateFingerFile

    def build(self) -> Kinematics:
        return Hand([self.finger.build() for _ in range(self.fingers)])


KinematicsFile = Annotated[SurrogateFingerFile | HandFile, Field(discriminator="model")]


class ActuatorFile(StrictModel):
    """Limits of each actuator (all fingers alike)."""

    kind: Literal["geared", "force_source"]
    force_limit_N: PositiveFloat
    max_speed_m_s: PositiveFloat
    stroke_m: Range


class LinearSensorFile(StrictModel):
    """A sensor reading one value in SI units: quantised to ``resolution``, Gaussian noise of
    standard deviation ``noise_std``, clipped to ``range``."""

    resolution: PositiveFloat
    noise_std: NonNegativeFloat
    range: Range


class PotentiometerFile(StrictModel):
    """An ADC of ``bits`` over ``span_deg`` of rotation, with Gaussian noise."""

    bits: Annotated[int, Field(ge=4, le=24)]
    span_deg: PositiveFloat
    noise_std_deg: NonNegativeFloat

    @property
    def resolution_rad(self) -> float:
        import math

        return float(math.radians(self.span_deg) / (2**self.bits))


class SensorsFile(StrictModel):
    stroke_m: LinearSensorFile
    force_N: LinearSensorFile
    potentiometer: PotentiometerFile
    fsr_N: LinearSensorFile


class DeviceFile(StrictModel):
    """The schema of ``device.yaml``."""

    name: Annotated[str, Field(min_length=1)]
    description: str = ""
    kinematics: KinematicsFile
    actuator: ActuatorFile
    sensors: SensorsFile


@dataclass(frozen=True)
class DeviceDescription:
    """A loaded device description.

    Attributes:
        name: the device's name.
        description: what it is, in a sentence or two.
        path: the description file.
        kinematics: the built kinematic model (n, m, forward, jacobian, inverse, ...).
        actuator: per-actuator limits (force [N], speed [m/s], stroke range [m]).
        sensors: sensor models (resolution, noise, range).
        files: the other files in the device folder by name (``can.dbc``, configs, ...).
    """

    name: str
    description: str
    path: Path
    kinematics: Kinematics
    actuator: ActuatorFile
    sensors: SensorsFile
    files: dict[str, Path]


def load_device(path: str | Path) -> DeviceDescription:
    """Read and validate a device description (``devices/<device>/device.yaml``).

    Args:
        path: the description file, or the name of a shipped device (``"index_finger"``,
            ``"hand"``: the folders that ``qprender info`` lists), which works from any
            folder once qprender is installed.

    Raises:
        ConfigFileError: the file is missing, not YAML, or a field is wrong; the message
            names the file, the line and the dotted field. A name that is neither a file
            nor a shipped device lists the shipped devices.
    """
    p = _shipped_device(path) or Path(path)
    spec = validate_file(DeviceFile, p)
    folder = p.parent
    files = {str(f.relative_to(folder)): f for f in sorted(folder.rglob("*"))
             if f.is_file() and f != p}
    return DeviceDescription(
        name=spec.name, description=spec.description, path=p,
        kinematics=spec.kinematics.build(), actuator=spec.actuator, sensors=spec.sensors,
        files=files,
    )


def shipped_devices() -> list[str]:
    """The names of the device descriptions shipped with qprender."""
    return sorted(d.name for d in devices_dir().iterdir() if (d / "device.yaml").is_file())


def _shipped_device(name: str | Path) -> Path | None:
    """The shipped description a bare name (no folder, no suffix, not a file here) means."""
    if isinstance(name, Path):
        return None
    bare = Path(name)
    if bare.name != name or bare.suffix or bare.exists():
        return None
    candidate = devices_dir() / name / "device.yaml"
    if candidate.is_file():
        return candidate
    raise ConfigFileError(name, None, "", "neither a file nor a shipped device (shipped: "
                          + ", ".join(shipped_devices()) + ")")
