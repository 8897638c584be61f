"""Run configuration: one YAML file says which device, strategy, constraints, solver,
scenario, loop and safety limits to use.

Validated with pydantic v2 (unknown keys are errors; strings never become numbers or
booleans). ``device.kind``, ``strategy.name``, ``scenario.name``, each constraint's
``name`` and ``user_stiffness.kind`` select a variant; the variants are the schemas of the
registries in [`qprender.app.schemas`][qprender.app.schemas] (plugins included), each of which
builds its
object (``build(BuildContext)``). This module holds the run file itself: the solver,
control and safety sections, the run's union of the registered schemas, and loading. SI
units; a field in another unit carries it in its name (``limits_deg``). Relative paths are
relative to the config file. Errors read ``file:line: dotted.field: what was expected (got
value)``. See docs/configuration.md and docs/plugins.md.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Union, get_args

import numpy as np
from pydantic import Field, ValidationError, create_model, field_validator

from .. import constraints as cons
from .. import strategies as strat
from ..can.calibration import calibration_path
from ..control.force_loop import ForceLoop
from ..control.safety import SafetyLimits
from ..device_description import DeviceDescription, StrictModel, load_device
from ..errors import ConfigurationError, QPRenderError
from ..registry import PluginError, Registry
from ..render import Renderer
from ..scenarios import Scenario
from ..solvers import available_solvers, loop_solvers
from ..solvers.registry import check_settings
from ..yamlio import ConfigFileError, first_error, is_study, read_yaml, validate_file
from .bus_options import BusOptions
from .bus_options import apply as apply_bus_options
from .schemas.base import (
    MAX_FORCE,
    BuildContext,
    ConstraintSchema,
    DeviceSchema,
    EstimatorSchema,
    Force,
    Gain,
    NonNegative,
    PerJoint,
    Positive,
    ScenarioSchema,
    Seconds,
    StrategySchema,
    default_of,
)
from .schemas.constraints import CONSTRAINTS, ActuatorSaturationSchema
from .schemas.devices import DEVICES
from .schemas.estimators import ESTIMATORS
from .schemas.scenarios import SCENARIOS
from .schemas.strategies import STRATEGIES, OperationalSpaceSchema

#: the base classes a plugin's schema subclasses, re-exported where plugins import them
__all__ = ["BuildContext", "ConstraintSchema", "DeviceSchema", "EstimatorSchema",
           "NonNegative", "PerJoint", "Positive", "Run", "RunConfig", "ScenarioSchema",
           "StrategySchema", "build_strategy", "condition_model", "default_of",
           "load_config", "run_config_model"]

#: the runtime class whose defaults the safety section takes (written once, there)
_SAFETY_DEFAULTS = SafetyLimits(max_force=1.0)  # every default but the force, which is required


# --- solver, scenario, control, safety ---------------------------------------------------
class SolverConfig(StrictModel):
    name: str = default_of(Renderer, "solver")
    settings: dict[str, float | int | bool] = Field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _known(cls, name: str) -> str:
        names = available_solvers()
        if name not in names:
            raise ValueError(f"unknown or unavailable solver {name!r}; available here: "
                             f"{', '.join(names)}")
        loop = loop_solvers()
        if name not in loop:
            raise ValueError(f"{name} has no iteration or time limit that qprender can set, "
                             "so it cannot run the device loop (it runs in `qprender bench` "
                             f"and through the API); bounded solvers here: {', '.join(loop)}")
        return name


class ForceLoopSchema(StrictModel):
    """The host PI force loop for PWM devices [m/s per N, m/s² per N]."""

    kp: Gain = 0.006
    ki: Gain = 10.0

    def build(self, max_speed: float, m: int) -> ForceLoop:
        """The loop for ``m`` actuators whose top stroke speed is ``max_speed`` [m/s]."""
        return ForceLoop(self.kp, self.ki, max_speed, m)


class ControlConfig(StrictModel):
    rate_hz: Annotated[float, Field(ge=1, le=20000)] = 1000.0
    duration: Seconds | None = None
    realtime: bool = False
    force_loop: ForceLoopSchema = ForceLoopSchema()
    #: pin the paced loop to this CPU (off by default; docs/control-loop.md)
    cpu: Annotated[int, Field(ge=0, le=1023)] | None = None
    #: run the paced loop under SCHED_FIFO at this priority (off by default)
    realtime_priority: Annotated[int, Field(ge=1, le=99)] | None = None


class SafetyLimitsSchema(StrictModel):
    """Limits of the safety filter (see docs/safety.md). The watchdog fields are bounded
    to ranges that keep each reaction within a fraction of a second; ``max_force_N`` may
    not exceed the actuator's rating (checked against the device description)."""

    max_force_N: Force
    # the defaults are written once, in control.SafetyLimits
    max_slew_N_per_s: Annotated[float, Field(gt=0, le=MAX_FORCE * 20000)] = \
        _SAFETY_DEFAULTS.max_slew
    engage_time: Annotated[float, Field(ge=0, le=5.0)] = _SAFETY_DEFAULTS.engage_time
    hold_periods: Annotated[int, Field(ge=0, le=50)] = _SAFETY_DEFAULTS.hold_periods
    max_deadline_misses: Annotated[int, Field(ge=1, le=50)] = _SAFETY_DEFAULTS.max_deadline_misses
    stale_after: Annotated[float, Field(gt=0, le=0.1)] = _SAFETY_DEFAULTS.stale_after
    fault_window: Annotated[int, Field(ge=10, le=100_000)] = _SAFETY_DEFAULTS.fault_window
    max_window_faults: Annotated[int, Field(ge=1)] = _SAFETY_DEFAULTS.max_window_faults
    max_window_misses: Annotated[int, Field(ge=1)] = _SAFETY_DEFAULTS.max_window_misses

    def build(self) -> SafetyLimits:
        """The [`SafetyLimits`][qprender.control.SafetyLimits] this section gives."""
        return SafetyLimits(self.max_force_N, self.max_slew_N_per_s, self.engage_time,
                            self.hold_periods, self.max_deadline_misses, self.stale_after,
                            self.fault_window, self.max_window_faults, self.max_window_misses)


class RunConfig(StrictModel):
    """The shape of a run configuration file. Validate with `run_config_model()`,
    whose strategy, constraint, scenario and estimator sections are the unions of the
    schemas registered now ([`qprender.registry`][qprender.registry], plugins included)."""

    #: one of the device kinds' schemas (the registry's union, see run_config_model)
    device: DeviceSchema
    strategy: StrategySchema
    constraints: list[ConstraintSchema] = Field(default_factory=list)
    solver: SolverConfig = SolverConfig()
    scenario: ScenarioSchema
    control: ControlConfig = ControlConfig()
    safety: SafetyLimitsSchema


def _choice(registry: Registry, base: type[StrictModel], key: str,
            replace: dict[str, Any] | None = None) -> Any:
    """The discriminated union of a registry's schemas, each checked to be a ``base`` whose
    ``key`` literal is its registry name (``replace``: schemas to use instead of some)."""
    schemas = []
    for name, loaded in registry.load_all().items():
        schema = (replace or {}).get(name, loaded)
        if not (isinstance(schema, type) and issubclass(schema, base)):
            raise PluginError(registry.field, f"{registry.kind} {name!r} "
                              f"({registry.entry(name).origin}) must be a subclass of "
                              f"qprender.app.config.{base.__name__}, got {schema!r}", name)
        field = schema.model_fields.get(key)
        if field is None or get_args(field.annotation) != (name,):
            raise PluginError(registry.field, f"{registry.kind} {name!r} "
                              f"({registry.entry(name).origin}): {schema.__name__}.{key} "
                              f"must be Literal[{name!r}]", name)
        schemas.append(schema)
    if len(schemas) == 1:
        return schemas[0]
    return Annotated[Union[tuple(schemas)], Field(discriminator=key)]  # noqa: UP007


class ConditionConfig(StrictModel):
    """A rendering condition of a study: a strategy section and constraint sections, in the
    run configuration's schemas (validate with `condition_model()`)."""

    strategy: StrategySchema
    constraints: list[ConstraintSchema] = Field(default_factory=list)


_MODELS: dict[tuple[Any, ...], Any] = {}


def _made_once(kind: str, registries: tuple[Registry, ...], make: Callable[[], Any]) -> Any:
    """``make()``, once per set of names registered in ``registries`` (plugins included)."""
    key = (kind, *(tuple(r.names()) for r in registries))
    if key not in _MODELS:
        _MODELS[key] = make()
    return _MODELS[key]


def _rendering_sections() -> tuple[Any, Any]:
    """The strategy section's union and the constraints list's item union."""
    estimator = _choice(ESTIMATORS, EstimatorSchema, "kind")
    # the one schema with a nested registry: its estimator field becomes that union
    operational = create_model("OperationalSpaceSchema", __base__=OperationalSpaceSchema,
                               __module__=__name__, user_stiffness=(estimator, ...))
    strategy = _choice(STRATEGIES, StrategySchema, "name", {"operational_space": operational})
    constraints: Any = list[_choice(CONSTRAINTS, ConstraintSchema, "name")]  # type: ignore[misc]
    return strategy, constraints


def run_config_model() -> type[RunConfig]:
    """`RunConfig` with its sections' unions over the device kinds, strategies,
    constraints, scenarios and estimators registered now (built-ins and plugins): a
    subclass made once per set of names.

    Raises:
        PluginError: a plugin's schema cannot be loaded or is not a proper schema.
    """
    def make() -> type[RunConfig]:
        strategy, constraints = _rendering_sections()
        return create_model(
            "RunConfig", __base__=RunConfig, __module__=__name__,
            device=(_choice(DEVICES, DeviceSchema, "kind"), ...), strategy=(strategy, ...),
            constraints=(constraints, Field(default_factory=list)),
            scenario=(_choice(SCENARIOS, ScenarioSchema, "name"), ...))

    model: type[RunConfig] = _made_once(
        "run", (STRATEGIES, CONSTRAINTS, SCENARIOS, ESTIMATORS, DEVICES), make)
    return model


def condition_model() -> type[ConditionConfig]:
    """`ConditionConfig` over the strategies, constraints and estimators registered
    now (as `run_config_model()`; a study's condition names no device or scenario).

    Raises:
        PluginError: as `run_config_model()`.
    """
    def make() -> type[ConditionConfig]:
        strategy, constraints = _rendering_sections()
        return create_model(
            "ConditionConfig", __base__=ConditionConfig, __module__=__name__,
            strategy=(strategy, ...), constraints=(constraints, Field(default_factory=list)))

    model: type[ConditionConfig] = _made_once(
        "condition", (STRATEGIES, CONSTRAINTS, ESTIMATORS), make)
    return model


def build_strategy(section: Mapping[str, Any], n: int, m: int,
                   user_stiffness: np.ndarray | None = None) -> strat.Strategy:
    """The strategy a configuration's ``strategy`` section describes, for a device of ``n``
    joints and ``m`` actuators given by their counts alone (random states, a notebook):
    the section is validated by its registered schema and built as a run would build it.

    Args:
        section: the ``strategy`` mapping, as in YAML (``{"name": "force_space",
            "stiffness": 0.5}``).
        user_stiffness: K_st, n×n [N·m/rad], as a fixed matrix for a strategy whose schema
            has a ``user_stiffness`` field the section does not give.

    Raises:
        ConfigurationError: an unknown name or a bad field (the message names it), or a
            schema that needs a device description.
    """
    section = dict(section)
    schema = STRATEGIES.load(str(section.get("name")))
    if user_stiffness is not None and "user_stiffness" in getattr(schema, "model_fields", {}) \
            and "user_stiffness" not in section:
        section["user_stiffness"] = {"kind": "fixed",
                                     "matrix": np.asarray(user_stiffness).tolist()}
    data = {"strategy": section}
    try:
        spec = condition_model().model_validate(data)
    except ValidationError as exc:
        field, message = first_error(exc, data)
        raise ConfigurationError(field, message) from None
    return spec.strategy.build(BuildContext(Path.cwd(), None, "strategy", joints=(n, m)))


@dataclass
class Run:
    """A validated configuration with its objects built.

    Attributes:
        path: the config file. spec: the validated schema. device: the loaded description.
        strategy, constraints, scenario: ready to use. solver: name. dt: control period [s].
        duration: run length [s]. steps: duration × rate.
    """

    path: Path
    spec: RunConfig
    device: DeviceDescription
    dbc: Path | None
    strategy: strat.Strategy
    constraints: list[cons.Constraint]
    scenario: Scenario
    solver: str
    dt: float
    duration: float

    @property
    def steps(self) -> int:
        return round(self.duration / self.dt)

    @property
    def calibration_file(self) -> Path:
        """Where this run's calibration is read (and ``qprender calibrate`` writes it):
        ``device.calibration`` relative to the config, else beside the description."""
        return self.spec.device.calibration_file(self.path) or calibration_path(self.device)


def _build(path: Path, spec: RunConfig) -> Run:
    dev_path = (path.parent / spec.device.description).resolve()
    device = load_device(dev_path)
    n = device.kinematics.n
    dt = 1.0 / spec.control.rate_hz
    ctx = BuildContext(path, device, "strategy", dt=dt)
    strategy = spec.strategy.build(ctx)
    constraints: list[cons.Constraint] = []
    limits = [float(np.min(c.limit)) for c in spec.constraints
              if isinstance(c, ActuatorSaturationSchema)]
    for i, c in enumerate(spec.constraints):
        constraint = c.build(BuildContext(path, device, f"constraints.{i}", dt=dt,
                                          actuator_limit=min(limits, default=None)))
        if constraint.requires_pose_variable and not strategy.has_pose_variable:
            raise ConfigurationError(
                f"constraints.{i}.name", f"{c.name} bounds the proxy pose and needs "
                f"strategy operational_space (got {spec.strategy.name})", c.name)
        constraints.append(constraint)
    scenario = spec.scenario.build(BuildContext(path, device, "scenario", dt=dt))
    _check_against_rating(spec, device)
    _check_against_workspace(spec, device, n)
    check_settings(spec.solver.name, dict(spec.solver.settings))
    duration = spec.control.duration or scenario.duration
    if round(duration / dt) < 1:
        raise ConfigurationError("control.duration", f"{duration:g} s is shorter than one "
                                 f"period ({dt:g} s at {spec.control.rate_hz:g} Hz)", duration)
    spec.device.check(spec, device, path)
    dbc = spec.device.message_database(path, device)
    return Run(path, spec, device, dbc, strategy, constraints, scenario, spec.solver.name,
               dt, duration)


def _check_against_workspace(spec: RunConfig, device: DeviceDescription, n: int) -> None:
    """Scenario poses the finger cannot take are refused (a grasp object at 300° would
    validate and run as nonsense): the object and the start of a grasp, and the extremes
    center ± amplitude of a trajectory, lie within the device's joint range."""
    lo, hi = (np.degrees(v) for v in device.kinematics.x_range)
    for name, pose in spec.scenario.poses_deg(n):
        bad = np.flatnonzero((pose < lo - 1e-9) | (pose > hi + 1e-9))
        if bad.size:
            j = int(bad[0])
            what = "" if name != "center_deg" else " (center ± amplitude)"
            raise ConfigurationError(
                f"scenario.{name}", f"{pose[j]:g}°{what} on joint {j} is outside the joint "
                f"range {lo[j]:g}–{hi[j]:g}° of {device.name}", pose[j])


def _check_against_rating(spec: RunConfig, device: DeviceDescription) -> None:
    """Limits that the device cannot honour are refused before anything is opened."""
    rating = device.actuator.force_limit_N
    if spec.safety.max_force_N > rating:
        raise ConfigurationError("safety.max_force_N", f"{spec.safety.max_force_N:g} N is "
                                 f"above the actuator's rating of {rating:g} N "
                                 f"({device.name})", spec.safety.max_force_N)
    slew_step = spec.safety.max_slew_N_per_s / spec.control.rate_hz
    if slew_step > rating * (1 + 1e-12):
        raise ConfigurationError("safety.max_slew_N_per_s", f"{spec.safety.max_slew_N_per_s:g} "
                                 f"N/s moves the set-point {slew_step:g} N in one period, more "
                                 f"than the actuator's rating of {rating:g} N ({device.name}): "
                                 f"at most {rating * spec.control.rate_hz:g} N/s at "
                                 f"{spec.control.rate_hz:g} Hz", spec.safety.max_slew_N_per_s)
    saturation = [(i, c) for i, c in enumerate(spec.constraints)
                  if isinstance(c, ActuatorSaturationSchema)]
    for i, c in saturation:
        limit = max(np.ravel(c.limit))
        if limit > rating:
            raise ConfigurationError(f"constraints.{i}.limit", f"{limit:g} N is above the "
                                     f"actuator's rating of {rating:g} N ({device.name})",
                                     c.limit)
    coupling = [c.name for c in spec.constraints if c.couples_actuators]
    if spec.solver.name == "closed-form" and device.kinematics.m > 1 and coupling:
        raise ConfigurationError("solver.name", "closed-form cannot solve rows that couple "
                                 f"the {device.kinematics.m} actuators ({', '.join(coupling)}); "
                                 "use daqp, osqp or clarabel", spec.solver.name)
    s = spec.safety
    if s.max_window_faults >= s.fault_window or s.max_window_misses >= s.fault_window:
        raise ConfigurationError("safety.fault_window", f"must be larger than "
                                 "max_window_faults and max_window_misses (got "
                                 f"{s.fault_window})", s.fault_window)


def load_config(path: str | Path, bus: BusOptions | None = None) -> Run:
    """Read, validate and build a run configuration.

    Args:
        path: the configuration file.
        bus: CAN bus options over the file's ``device`` fields, validated as they are
            ([`qprender.app.bus_options`][qprender.app.bus_options]).

    Raises:
        ConfigFileError: any problem, naming the file, the line and the dotted field.
        ValueError: ``bus`` given for a device that is not on CAN, or a bad
            ``--bus-kwargs`` pair (naming the option).
    """
    p = Path(path)
    data, marks = read_yaml(p)
    if bus is not None and bus.given() and isinstance(data, dict):
        data = {**data, "device": apply_bus_options(data.get("device") or {}, bus)}
    if is_study(data):
        raise ConfigFileError(p, None, "", "this is a study configuration: run it with "
                              "`qprender study`")
    try:
        model = run_config_model()
    except PluginError as exc:  # an installed plugin is broken: say which, at no line
        raise ConfigFileError(p, None, "", str(exc)) from None
    spec = validate_file(model, p, data, marks)
    try:
        return _build(p, spec)
    except ConfigFileError:
        raise
    except QPRenderError as exc:
        field = getattr(exc, "field", "") or ""
        loc = tuple(int(part) if part.isdigit() else part for part in field.split(".") if part)
        line = next((marks[loc[:k]] for k in range(len(loc), 0, -1) if loc[:k] in marks), None)
        message = str(exc)
        if field and message.startswith(field + ": "):
            message = message[len(field) + 2:]
        raise ConfigFileError(p, line, field, message) from None
