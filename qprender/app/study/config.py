"""The study configuration (YAML), validated with pydantic: every error names the file, the
line and the dotted field."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, create_model, field_validator, model_validator

from ...device_description import DeviceDescription, StrictModel, load_device, shipped_devices
from ...errors import ConfigurationError, PluginError, QPRenderError
from ...resources import devices_dir
from ...scenarios import TrajectoryTracking
from ...yamlio import ConfigFileError, is_study, read_yaml, validate_file
from ..config import condition_model
from ..schemas.base import (
    Angle,
    Energy,
    Force,
    JointDamping,
    JointStiffness,
    NonNegativeEnergy,
    PositiveAngle,
    Seconds,
    default_of,
)
from ..schemas.scenarios import GraspCycle, GraspSettings
from .conditions import builtin_conditions, with_stiffness
from .experiment import finger_modules
from .settings import Settings
from .subjects import Population

#: the defaults of the settings every trial shares, and of the population
_SETTINGS = Settings()
_POPULATION = Population()

#: a positive quantity with no physical bound of its own (a ratio, a length in mm)
Positive = Annotated[float, Field(gt=0, le=1e6)]
#: [low, high] of positive values (a population range)
Interval = Annotated[list[Positive], Field(min_length=2, max_length=2)]
Pair = Annotated[list[float], Field(min_length=2, max_length=2)]
AnglePair = Annotated[list[Angle], Field(min_length=2, max_length=2)]
#: a condition's name: built-in ([`CONDITIONS`][qprender.app.study.conditions.CONDITIONS]) or one
# the
#: study's ``conditions:`` adds (checked in `load_study()`)
Condition = Annotated[str, Field(min_length=1)]


def _ordered(value: list[float] | None) -> list[float] | None:
    if value is not None and value[0] > value[1]:
        raise ValueError(f"must be [low, high], got {value}")
    return value


class PopulationConfig(StrictModel):
    """Uniform ranges subjects are drawn from (docs/simulator.md)."""

    # the defaults are written once, in subjects.Population
    stiffness: Annotated[list[JointStiffness], Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: list(_POPULATION.stiffness))
    damping: Annotated[list[JointDamping], Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: list(_POPULATION.damping))
    L1_mm: Annotated[list[Annotated[float, Field(gt=0, le=1000)]],
                     Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: list(_POPULATION.L1_mm))
    L2_mm: Annotated[list[Annotated[float, Field(gt=0, le=1000)]],
                     Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: list(_POPULATION.L2_mm))
    #: the PIP's stiffness over the MCP's (a hypertonic finger); off: drawn like the MCP's
    pip_ratio: Interval | None = None if _POPULATION.pip_ratio is None else list(
        _POPULATION.pip_ratio)
    #: the joints' stiffness correlation ρ, K₁₂ = ρ·√(K₁₁K₂₂)
    coupling: Pair = Field(default_factory=lambda: list(_POPULATION.coupling))

    _check = field_validator("stiffness", "damping", "L1_mm", "L2_mm", "pip_ratio",
                             "coupling")(_ordered)

    @field_validator("coupling")
    @classmethod
    def _correlation(cls, value: list[float]) -> list[float]:
        if not all(-1.0 < v < 1.0 for v in value):
            raise ValueError("must be within (−1, 1) (a correlation)")
        return value

    def build(self) -> Population:
        def pair(v: list[float]) -> tuple[float, float]:
            return (v[0], v[1])

        return Population(pair(self.stiffness), pair(self.damping), pair(self.L1_mm),
                          pair(self.L2_mm),
                          None if self.pip_ratio is None else pair(self.pip_ratio),
                          pair(self.coupling))


class GraspConfig(GraspSettings):
    """Virtual grasping (paper §IV-B): the run configuration's grasp, and the conditions."""

    conditions: Annotated[list[Condition], Field(min_length=1)] = Field(
        default_factory=lambda: ["force_space", "operational_space", "operational_space_rls",
                                 "operational_space_rls_tank", "actuator_space", "naive"])


class CycleConfig(GraspCycle):
    """A closed grasp cycle ([`GraspAndRelease`][qprender.scenarios.GraspAndRelease]): close onto a
    per-joint wall, hold, open back to the start, rest. Its net energy is the passivity
    measure: a passive rendering returns at most what it received."""

    conditions: Annotated[list[Condition], Field(min_length=1)] = Field(
        default_factory=lambda: ["force_space", "operational_space", "operational_space_rls",
                                 "operational_space_rls_tank", "actuator_space", "naive"])

    @property
    def duration(self) -> float:
        return 2 * self.rest_time + self.closing_time + self.hold_time + self.opening_time


class InsideTrajectory(StrictModel):
    """A sinusoid along the reachable curve: the MCP swing is given, the PIP follows the
    curve of the nominal subject (fitted over the swing)."""

    mcp_center_deg: Angle = 22.5
    mcp_amplitude_deg: PositiveAngle = 12.0


class ExplicitTrajectory(StrictModel):
    """A sinusoid given per joint."""

    center_deg: AnglePair
    amplitude_deg: AnglePair


#: A tracking trajectory's name, and both in report order.
Trajectory = Literal["inside", "beyond"]
TRAJECTORIES: tuple[Trajectory, ...] = ("inside", "beyond")


class TrackingConfig(StrictModel):
    """Trajectory tracking (paper §IV-C), relaxed user."""

    conditions: Annotated[list[Condition], Field(min_length=2)] = Field(
        default_factory=lambda: ["force_space", "operational_space", "operational_space_rls",
                                 "actuator_space", "actuator_space_avg", "naive"])
    period: Seconds = default_of(TrajectoryTracking, "period")
    cycles: Annotated[int, Field(ge=1, le=1_000_000)] = default_of(TrajectoryTracking,
                                                                  "cycles")
    inside: InsideTrajectory = InsideTrajectory()
    beyond: ExplicitTrajectory = ExplicitTrajectory(center_deg=[25.0, 30.0],
                                                    amplitude_deg=[15.0, 20.0])
    #: the trajectories tracked (default both; a population study takes 'inside' alone)
    trajectories: Annotated[list[Trajectory], Field(min_length=1)] = Field(
        default_factory=lambda: list(TRAJECTORIES))

    @field_validator("trajectories")
    @classmethod
    def _distinct(cls, value: list[str]) -> list[str]:
        if len(set(value)) != len(value):
            raise ValueError("each trajectory once")
        return value


class SweepConfig(StrictModel):
    """Errors and delivered energy against the rendering stiffness k."""

    stiffness: Annotated[list[JointStiffness], Field(min_length=1)] = Field(
        default_factory=lambda: [0.1, 0.25, 0.5, 1.0, 2.0])
    conditions: Annotated[list[Condition], Field(min_length=1)] = Field(
        default_factory=lambda: ["force_space", "operational_space", "actuator_space",
                                 "naive"])
    trajectory: Literal["inside", "beyond"] = "inside"
    cycles: Annotated[int, Field(ge=1, le=1_000_000)] = 1


class StudyConfig(StrictModel):
    """A study: the device, the population, and the three experiments."""

    #: the device description: a file relative to this one, or a shipped device by name
    device: str
    seed: Annotated[int, Field(ge=0)] = 0
    subjects: Annotated[int, Field(ge=2, le=1_000_000)] = 8
    # the shared settings' defaults are written once, in experiment.Settings
    rate_hz: Annotated[float, Field(ge=1, le=20000)] = 1.0 / _SETTINGS.dt
    stiffness: JointStiffness = _SETTINGS.stiffness
    force_limit_N: Force = _SETTINGS.force_limit
    tank_capacity_J: Energy = _SETTINGS.tank_capacity
    tank_initial_J: NonNegativeEnergy = _SETTINGS.tank_initial
    solver: str = _SETTINGS.solver
    #: the simulated actuator's force lag (time constant) [s]; 0: the force is the set-point
    force_lag_s: Annotated[float, Field(ge=0, le=1.0)] = _SETTINGS.force_lag
    population: PopulationConfig = PopulationConfig()
    grasp: GraspConfig | None = GraspConfig()
    cycle: CycleConfig | None = CycleConfig()
    tracking: TrackingConfig | None = TrackingConfig()
    sweep: SweepConfig | None = SweepConfig()
    #: conditions the experiments may name besides the built-in ones: name → a strategy
    #: section and constraint sections, as in a run configuration, without a stiffness
    conditions: dict[str, dict[str, Any]] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _something_to_do(self) -> StudyConfig:
        if (self.grasp is None and self.cycle is None and self.tracking is None
                and self.sweep is None):
            raise ValueError("grasp, cycle, tracking and sweep are all off: nothing to run")
        return self


@dataclass(frozen=True)
class Study:
    """A loaded study: its configuration, the resolved device file and shared settings."""

    path: Path
    spec: StudyConfig
    device_path: Path
    device: DeviceDescription
    settings: Settings
    #: every condition the study may run, by name: the built-in ones and its own
    conditions: dict[str, dict[str, Any]] = field(default_factory=dict)

    def with_subjects(self, subjects: int) -> Study:
        """The same study with another number of subjects."""
        spec = self.spec.model_copy(update={"subjects": subjects})
        return dataclasses.replace(self, spec=spec)

    def with_cycles(self, cycles: int) -> Study:
        """The same study with ``cycles`` tracking (and sweep) cycles."""
        update: dict[str, Any] = {}
        if self.spec.tracking is not None:
            update["tracking"] = self.spec.tracking.model_copy(update={"cycles": cycles})
        if self.spec.sweep is not None:
            update["sweep"] = self.spec.sweep.model_copy(update={"cycles": cycles})
        return dataclasses.replace(self, spec=self.spec.model_copy(update=update))


def _check_conditions(path: Path, spec: StudyConfig, marks: dict[tuple[Any, ...], int],
                      builtin: dict[str, dict[str, Any]]) -> None:
    """Validate the study's own conditions with the run configuration's schemas (at the
    study's k), naming the file, the line and the field of the first error."""
    staged = {}
    for name, section in spec.conditions.items():
        field = f"conditions.{name}"
        if name in builtin:
            raise ConfigFileError(path, marks.get(("conditions", name)), field, "a built-in "
                                  "condition: give yours a name of its own")
        try:
            staged[name] = with_stiffness(section, spec.stiffness, field)
        except ConfigurationError as exc:
            raise ConfigFileError(path, marks.get(("conditions", name, "strategy",
                                                   "stiffness")), exc.field,
                                  exc.message) from None
    if staged:
        try:
            model_of_one = condition_model()
        except PluginError as exc:  # an installed plugin is broken: say which
            raise ConfigFileError(path, None, "", str(exc)) from None
        sections: Any = dict[str, model_of_one]  # type: ignore[valid-type]
        model = create_model("StudyConditions", __base__=StrictModel,
                             conditions=(sections, ...))
        validate_file(model, path, {"conditions": staged}, marks)


def _device_path(path: Path, device: str, line: int | None) -> Path:
    """The study's device description: a file (relative to the study), or a shipped device
    by name."""
    local = (path.parent / device).resolve()
    if local.is_file():
        return local
    shipped = shipped_devices()
    if device in shipped:
        return (devices_dir() / device / "device.yaml").resolve()
    raise ConfigFileError(path, line, "device", f"{device!r}: no such file here, and not a "
                          f"shipped device ({', '.join(shipped)})")


def load_study(path: str | Path) -> Study:
    """Read and validate a study configuration.

    Raises:
        ConfigFileError: naming the file, the line and the dotted field.
    """
    p = Path(path)
    data, marks = read_yaml(p)
    if not is_study(data):
        raise ConfigFileError(p, None, "", "this is a run configuration: run it with "
                              "`qprender run`")
    spec = validate_file(StudyConfig, p, data, marks)
    device_path = _device_path(p, spec.device, marks.get(("device",)))
    try:
        device = load_device(device_path)
    except ConfigFileError:
        raise
    except (OSError, QPRenderError) as exc:
        raise ConfigFileError(p, marks.get(("device",)), "device", str(exc)) from None
    try:
        finger_modules(device.kinematics)
    except ConfigurationError as exc:
        raise ConfigFileError(p, marks.get(("device",)), "device", exc.message) from None
    from ...solvers import available_solvers

    if spec.solver not in available_solvers():
        raise ConfigFileError(p, marks.get(("solver",)), "solver",
                              f"unknown or not installed: {spec.solver!r}; available: "
                              f"{', '.join(available_solvers())}")
    settings = Settings(stiffness=spec.stiffness, force_limit=spec.force_limit_N,
                        dt=1.0 / spec.rate_hz, tank_capacity=spec.tank_capacity_J,
                        tank_initial=spec.tank_initial_J,
                        solver=spec.solver, force_lag=spec.force_lag_s)
    conditions = builtin_conditions(settings)
    _check_conditions(p, spec, marks, conditions)
    conditions.update(spec.conditions)
    for experiment in ("grasp", "cycle", "tracking", "sweep"):
        section = getattr(spec, experiment)
        for i, name in enumerate(section.conditions if section is not None else []):
            if name not in conditions:
                raise ConfigFileError(p, marks.get((experiment, "conditions", i)),
                                      f"{experiment}.conditions.{i}", f"unknown condition "
                                      f"{name!r}; known: {', '.join(conditions)}")
    return Study(p, spec, device_path, device, settings, conditions)
