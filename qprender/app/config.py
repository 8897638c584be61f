"""Run configuration: one YAML file says which device, strategy, constraints, solver,
scenario, loop and safety limits to use.

Validated with pydantic v2 (unknown keys are errors; strings never become numbers or
booleans). ``device.kind``, ``strategy.name``, ``scenario.name``, each constraint's
``name`` and ``user_stiffness.kind`` select a variant; the strategy, constraint, scenario
and estimator variants are the schemas of :mod:`qprender.registry` (plugins included),
each of which builds its object (``build(BuildContext)``). SI units; a field in another
unit carries it in its name (``limits_deg``). Relative paths are relative to the config
file. Errors read ``file:line: dotted.field: what was expected (got value)``. See
docs/configuration.md and docs/plugins.md.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Mapping
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, Union, get_args

import numpy as np
import scipy.linalg
from pydantic import Field, ValidationError, create_model, field_validator

from .. import constraints as cons
from .. import strategies as strat
from ..can.calibration import calibration_path
from ..constraints.observer import rated_margin, sensor_margin
from ..control.safety import SafetyLimits
from ..device import Device
from ..device_description import DeviceDescription, StrictModel, load_device
from ..errors import ConfigurationError, QPRenderError
from ..registry import (
    CONSTRAINTS,
    DEVICES,
    ESTIMATORS,
    SCENARIOS,
    STRATEGIES,
    PluginError,
    Registry,
)
from ..scenarios import FreeMotion, GraspAndRelease, Scenario, TrajectoryTracking, VirtualGrasp
from ..scenarios.virtual_grasp import LIMITS_DEG, SQUEEZE_DEG, START_DEG
from ..sim.simulator import Simulator
from ..solvers import available_solvers, loop_solvers
from ..solvers.registry import check_settings
from ..stiffness import (
    DifferenceQuotient,
    RecursiveLeastSquares,
    Regularizer,
    StiffnessLimits,
)
from ..strategies.actuator_space import workspace_average
from ..yamlio import ConfigFileError, first_error, is_study, read_yaml, validate_file

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
#: per-joint values: one, one per joint, or one finger's pattern repeated over a hand
PerJoint = Annotated[list[float], Field(min_length=1)]

def default_of(builder: Callable[..., Any], name: str) -> Any:
    """The default of argument ``name`` of ``builder`` (a class or a factory; a tuple as a
    list): a schema takes its defaults from what it builds, so that each is written once."""
    value = inspect.signature(builder).parameters[name].default
    if value is inspect.Parameter.empty:
        raise TypeError(f"{builder.__qualname__}({name}) has no default")
    return list(value) if isinstance(value, tuple) else value


#: the runtime classes whose defaults the schemas below take (written once, there)
_LIMITS = StiffnessLimits()
_SAFETY_DEFAULTS = SafetyLimits(max_force=1.0)  # every default but the force, which is required


# --- components: built by their schema, chosen by name from a registry -----------------
@dataclass(frozen=True)
class BuildContext:
    """What a component schema's ``build`` may read.

    Attributes:
        path: the configuration file (relative paths are relative to it).
        device: the loaded device description; ``None`` for a component built for bare
            joint and actuator counts (:func:`build_strategy`), which then reads ``joints``.
        field: the dotted field of the component ("strategy", "constraints.0"), which
            error messages name.
    """

    path: Path
    device: DeviceDescription | None
    field: str
    #: K_i of the strategy being built, n×n [N·m/rad] (for an estimator's blend toward it)
    rendering_stiffness: np.ndarray | None = None
    #: the control period [s]
    dt: float = 1e-3
    #: the smallest actuator_saturation limit of the configuration [N], if it has one
    actuator_limit: float | None = None
    #: the simulated subject's true K_st, n×n [N·m/rad] (a study's trial has one)
    true_stiffness: np.ndarray | None = None
    #: (n, m) when there is no device description
    joints: tuple[int, int] | None = None

    @property
    def description(self) -> DeviceDescription:
        """The device description, for a component that needs more than n and m.

        Raises:
            ConfigurationError: there is none (a component built for bare counts).
        """
        if self.device is None:
            raise ConfigurationError(self.field, "needs a device description (its actuator, "
                                     "sensors or kinematics), and none was given")
        return self.device

    @property
    def n(self) -> int:
        """Finger joints of the device."""
        return self._counts()[0]

    @property
    def m(self) -> int:
        """Actuators of the device."""
        return self._counts()[1]

    def _counts(self) -> tuple[int, int]:
        if self.device is None and self.joints is not None:
            return self.joints
        kin = self.description.kinematics
        return kin.n, kin.m

    def at(self, field: str) -> BuildContext:
        """The context of a sub-field (``ctx.at("user_stiffness")``)."""
        return dataclasses.replace(self, field=f"{self.field}.{field}")

    def radians(self, values: list[float], name: str) -> np.ndarray:
        """A per-joint field in degrees as radians for the device's n joints: one value,
        one per joint, or one finger's pattern repeated over a hand."""
        return _per_joint(values, self.n, f"{self.field}.{name}")

    def matrix(self, rows: list[list[float]], name: str) -> np.ndarray:
        """An n×n matrix field, or one finger's block repeated along a hand's diagonal."""
        return _matrix(rows, self.n, f"{self.field}.{name}")


class StrategySchema(StrictModel):
    """Base of a strategy's schema: a ``name`` literal (its registry name), the rendering
    stiffness K_i every strategy renders, and ``build``."""

    name: str
    #: K_i [N·m/rad]: one value, or one per joint
    stiffness: Positive | list[Positive]

    def build(self, ctx: BuildContext) -> strat.Strategy:
        """The strategy this section describes."""
        raise NotImplementedError(f"{type(self).__name__} does not define build()")


class ConstraintSchema(StrictModel):
    """Base of a constraint's schema."""

    name: str
    #: its rows couple several actuators (closed-form cannot solve them on a hand)
    couples_actuators: ClassVar[bool] = False

    def build(self, ctx: BuildContext) -> cons.Constraint:
        """The constraint this entry describes."""
        raise NotImplementedError(f"{type(self).__name__} does not define build()")


class ScenarioSchema(StrictModel):
    """Base of a scenario's schema."""

    name: str

    def build(self, ctx: BuildContext) -> Scenario:
        """The scenario this section describes."""
        raise NotImplementedError(f"{type(self).__name__} does not define build()")

    def poses_deg(self, n: int) -> list[tuple[str, np.ndarray]]:
        """(field, pose in degrees) the finger must be able to take; each is checked
        against the device's joint range before the run (default: none)."""
        return []


class EstimatorSchema(StrictModel):
    """Base of a user-stiffness (K_st) estimator's schema, chosen by ``kind``."""

    kind: str

    def build(self, ctx: BuildContext) -> Any:
        """The estimator (a fixed matrix or an object with ``current()``)."""
        raise NotImplementedError(f"{type(self).__name__} does not define build()")


class DeviceSchema(StrictModel):
    """Base of a device kind's schema (:mod:`qprender.app.devices`): a ``kind`` literal (its
    registry name), the device description, and ``open``."""

    kind: str
    #: the device description (``device.yaml``), relative to the config file
    description: str

    def check(self, spec: RunConfig, device: DeviceDescription, config: Path) -> None:
        """Checks of this section against the rest of the run, before anything is opened
        (raise :class:`~qprender.ConfigurationError` naming the field; default: none)."""

    def message_database(self, config: Path, device: DeviceDescription) -> Path | None:
        """The CAN message database this device speaks, if any (default: none)."""
        return None

    def calibration_file(self, config: Path) -> Path | None:
        """The calibration file this section names, if any (default: none, and the
        calibration is looked for beside the device description)."""
        return None

    def open(self, run: Run, seed: int | None, stack: ExitStack, *,
             skip_calibration: bool = False,
             relaxed_user: bool = False) -> tuple[Device, Simulator | None]:
        """Open the device; ``stack`` closes it. Returns the device and the simulator
        behind it (the device itself, an in-process emulator's, or ``None`` for real
        hardware). ``seed`` replaces a simulator's; ``skip_calibration`` opens a device
        that has none yet; ``relaxed_user`` makes a simulated user do nothing."""
        raise NotImplementedError(f"{type(self).__name__} does not define open()")


# --- strategy ----------------------------------------------------------------------------
class LimitsConfig(StrictModel):
    """Regularisation rows of an estimated K_st [N·m/rad]."""

    # the defaults are written once, in stiffness.StiffnessLimits
    margin: Positive = _LIMITS.margin
    k_min: Positive = _LIMITS.k_min
    k_max: Positive = _LIMITS.k_max
    max_step: Positive | None = _LIMITS.max_step
    blend: Annotated[float, Field(ge=0, lt=1)] = _LIMITS.blend

    def build(self, ctx: BuildContext) -> Regularizer:
        """The regularizer; a ``blend`` pulls the estimate toward the strategy's K_i."""
        target = ctx.rendering_stiffness if self.blend > 0 else None
        return Regularizer(StiffnessLimits(self.margin, self.k_min, self.k_max, self.max_step,
                                           self.blend, target))


class FixedKst(EstimatorSchema):
    kind: Literal["fixed"]
    matrix: list[list[float]]

    def build(self, ctx: BuildContext) -> np.ndarray:
        """The matrix itself: OperationalSpace renders with a fixed K_st as given (no
        estimator to update each step)."""
        return ctx.matrix(self.matrix, "matrix")


class SubjectKst(EstimatorSchema):
    """The simulated subject's true K_st (its passive stiffness plus the user's active
    stiffness): only a study's trial has one (``qprender study``)."""

    kind: Literal["subject"]

    def build(self, ctx: BuildContext) -> np.ndarray:
        if ctx.true_stiffness is None:
            raise ConfigurationError(f"{ctx.field}.kind", "'subject' is a simulated "
                                     "subject's true K_st, which only a study has; give the "
                                     "matrix instead (kind: fixed)", "subject")
        return np.asarray(ctx.true_stiffness, dtype=np.float64)


class DifferenceQuotientKst(EstimatorSchema):
    kind: Literal["difference_quotient"]
    initial: list[list[float]]
    min_dx_deg: Positive = 1.0
    limits: LimitsConfig = LimitsConfig()

    def build(self, ctx: BuildContext) -> DifferenceQuotient:
        return DifferenceQuotient(ctx.matrix(self.initial, "initial"),
                                  np.radians(self.min_dx_deg), self.limits.build(ctx))


class RlsKst(EstimatorSchema):
    kind: Literal["rls"]
    initial: list[list[float]]
    forgetting: Annotated[float, Field(gt=0, le=1)] = 0.999
    min_excitation_deg2: Positive = 1.0
    limits: LimitsConfig = LimitsConfig()

    def build(self, ctx: BuildContext) -> RecursiveLeastSquares:
        return RecursiveLeastSquares(ctx.matrix(self.initial, "initial"), self.forgetting,
                                     np.radians(1.0) ** 2 * self.min_excitation_deg2,
                                     regularizer=self.limits.build(ctx))


class ForceSpaceConfig(StrategySchema):
    name: Literal["force_space"]

    def build(self, ctx: BuildContext) -> strat.ForceSpace:
        return strat.ForceSpace(self.stiffness)


class OperationalSpaceConfig(StrategySchema):
    name: Literal["operational_space"]
    #: one of the estimators' schemas (the registry's union, see run_config_model)
    user_stiffness: EstimatorSchema

    def build(self, ctx: BuildContext) -> strat.OperationalSpace:
        k_i = np.diag(np.resize(np.asarray(self.stiffness, dtype=np.float64), ctx.n))
        sub = dataclasses.replace(ctx.at("user_stiffness"), rendering_stiffness=k_i)
        return strat.OperationalSpace(self.stiffness, self.user_stiffness.build(sub))


class ActuatorSpaceConfig(StrategySchema):
    name: Literal["actuator_space"]
    #: K_q per actuator; none: from the current J_a each step; ``workspace_average``: one
    #: constant averaged over the device's workspace (the paper's "avg")
    actuator_stiffness: Positive | list[Positive] | Literal["workspace_average"] | None = None

    def build(self, ctx: BuildContext) -> strat.ActuatorSpace:
        k_q = self.actuator_stiffness
        if k_q == "workspace_average":
            if not isinstance(self.stiffness, float | int):
                raise ConfigurationError(f"{ctx.field}.actuator_stiffness", "a workspace "
                                         "average needs one scalar stiffness k",
                                         self.stiffness)
            k_q = workspace_average(ctx.description.kinematics, float(self.stiffness))
        return strat.ActuatorSpace(self.stiffness, k_q)


class NaiveConfig(StrategySchema):
    name: Literal["naive"]

    def build(self, ctx: BuildContext) -> strat.Naive:
        return strat.Naive(self.stiffness)


# --- constraints -------------------------------------------------------------------------
class SaturationConfig(ConstraintSchema):
    name: Literal["actuator_saturation"]
    limit: Positive | list[Positive]

    def build(self, ctx: BuildContext) -> cons.ActuatorSaturation:
        return cons.ActuatorSaturation(self.limit)


class RateLimitConfig(ConstraintSchema):
    name: Literal["actuator_rate_limit"]
    max_step: Positive | list[Positive]

    def build(self, ctx: BuildContext) -> cons.ActuatorRateLimit:
        return cons.ActuatorRateLimit(self.max_step)


class JointLimitsConfig(ConstraintSchema):
    name: Literal["proxy_joint_limits"]
    lower_deg: list[float]
    upper_deg: list[float]
    couples_actuators: ClassVar[bool] = True

    def build(self, ctx: BuildContext) -> cons.ProxyJointLimits:
        return cons.ProxyJointLimits(np.radians(self.lower_deg), np.radians(self.upper_deg))


def _rated_stroke(ctx: BuildContext) -> float:
    """The largest stroke per period at the actuator's rated speed [m]."""
    return rated_margin(ctx.description.actuator.max_speed_m_s, ctx.dt)


def _trend_noise(ctx: BuildContext, window: int) -> float:
    """3σ of a ``window``-period trend of the device's stroke sensor [m per period]."""
    stroke = ctx.description.sensors.stroke_m
    return sensor_margin(stroke.resolution, stroke.noise_std, window)


def _energy_margin(ctx: BuildContext, window: int) -> float:
    """The default δ of the tank's rows: without a trend, the rated stroke per period;
    with one, the stroke sensor's part (3σ of the trend's noise)."""
    return _rated_stroke(ctx) if window == 0 else _trend_noise(ctx, window)


class EnergyTankConfig(ConstraintSchema):
    name: Literal["energy_tank"]
    capacity: Positive
    initial: NonNegative | None = None
    minimum: NonNegative = 0.0
    #: δ [m per period]; default: the rated stroke per period (window 0), else the sensor's
    margin: Positive | None = None
    window: Annotated[int, Field(ge=0, le=10_000)] = 0

    def build(self, ctx: BuildContext) -> cons.EnergyTank:
        margin = self.margin if self.margin is not None else _energy_margin(ctx, self.window)
        return cons.EnergyTank(self.capacity, self.initial, self.minimum, margin=margin,
                               window=self.window)


class PassivityControllerConfig(ConstraintSchema):
    name: Literal["passivity_controller"]
    #: the largest dissipating force [N]; default: the configuration's actuator_saturation
    #: limit, else the actuator's force_limit_N (never above it)
    limit: Positive | None = None
    #: the largest damping [N·s/m]; default: the limit reached at 2 % of the rated speed
    damping: Positive | None = None
    initial: NonNegative = 0.0
    #: δ, the largest stroke per period [m]; default: the rated stroke per period
    margin: Positive | None = None
    #: δ_t [m per period]; default: 3σ of the trend's sensor noise plus the rated stroke
    #: per period over the window's lag (N/2 periods at 1 % of the rated speed)
    trend_margin: Positive | None = None
    window: Annotated[int, Field(ge=1, le=10_000)] = 20

    def build(self, ctx: BuildContext) -> cons.PassivityController:
        act = ctx.description.actuator
        margin = self.margin if self.margin is not None else _rated_stroke(ctx)
        trend = self.trend_margin if self.trend_margin is not None else (
            _trend_noise(ctx, self.window) + 0.01 * margin * self.window / 2)
        saturation = ctx.actuator_limit if ctx.actuator_limit is not None else act.force_limit_N
        if self.limit is not None and self.limit > saturation:
            raise ConfigurationError(f"{ctx.field}.limit", f"{self.limit:g} N is above the "
                                     f"actuator's limit ({saturation:g} N): the dissipating "
                                     "force would be infeasible", self.limit)
        limit = self.limit if self.limit is not None else saturation
        damping = self.damping if self.damping is not None else (
            limit / (50.0 * act.max_speed_m_s))
        return cons.PassivityController(margin, limit, damping, trend_margin=trend,
                                        initial=self.initial, window=self.window)


# --- solver, scenario, control, safety ---------------------------------------------------
class SolverConfig(StrictModel):
    name: str = "daqp"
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


class FreeMotionConfig(ScenarioSchema):
    name: Literal["free_motion"]
    center_deg: PerJoint = Field(default_factory=lambda: [20.0, 25.0])
    amplitude_deg: PerJoint = Field(default_factory=lambda: [10.0, 10.0])
    period: Positive = default_of(FreeMotion, "period")
    active_stiffness: Positive = default_of(FreeMotion, "active_stiffness")
    duration: Positive = default_of(FreeMotion, "duration")

    def build(self, ctx: BuildContext) -> FreeMotion:
        return FreeMotion(ctx.radians(self.center_deg, "center_deg"),
                          ctx.radians(self.amplitude_deg, "amplitude_deg"), self.period,
                          self.active_stiffness, self.duration)


class GraspObject(StrictModel):
    """The virtual object and the closing user of the grasp scenarios."""

    limits_deg: PerJoint = Field(default_factory=lambda: list(LIMITS_DEG))
    start_deg: PerJoint = Field(default_factory=lambda: list(START_DEG))
    squeeze_deg: PerJoint = Field(default_factory=lambda: list(SQUEEZE_DEG))
    closing_time: Positive = default_of(VirtualGrasp, "closing_time")
    active_stiffness: Positive = default_of(VirtualGrasp, "active_stiffness")

    def poses(self, ctx: BuildContext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(limits, start, squeeze) for the device's joints [rad]: each field one value, one
        per joint, or one finger's pattern."""
        return (ctx.radians(self.limits_deg, "limits_deg"),
                ctx.radians(self.start_deg, "start_deg"),
                ctx.radians(self.squeeze_deg, "squeeze_deg"))

    def poses_deg(self, n: int) -> list[tuple[str, np.ndarray]]:
        return [("limits_deg", np.resize(np.asarray(self.limits_deg, dtype=float), n)),
                ("start_deg", np.resize(np.asarray(self.start_deg, dtype=float), n))]


class GraspSettings(GraspObject):
    """The virtual object and the closing user of :class:`~qprender.scenarios.VirtualGrasp`
    (shared by run and study configurations)."""

    duration: Positive = default_of(VirtualGrasp, "duration")


    def virtual_grasp(self, ctx: BuildContext) -> VirtualGrasp:
        """The scenario these settings describe, on the device of ``ctx``."""
        return VirtualGrasp(*self.poses(ctx), self.closing_time, self.active_stiffness,
                            self.duration)


class VirtualGraspConfig(GraspSettings, ScenarioSchema):
    name: Literal["virtual_grasp"]

    def build(self, ctx: BuildContext) -> VirtualGrasp:
        return self.virtual_grasp(ctx)


class GraspCycle(GraspObject):
    """The phases of :class:`~qprender.scenarios.GraspAndRelease` after the closing (shared
    by run and study configurations)."""

    hold_time: NonNegative = default_of(GraspAndRelease, "hold_time")
    opening_time: Positive = default_of(GraspAndRelease, "opening_time")
    rest_time: NonNegative = default_of(GraspAndRelease, "rest_time")

    def grasp_and_release(self, ctx: BuildContext) -> GraspAndRelease:
        """The scenario these settings describe, on the device of ``ctx``."""
        return GraspAndRelease(*self.poses(ctx), self.closing_time, self.hold_time,
                               self.opening_time, self.rest_time, self.active_stiffness)


class GraspAndReleaseConfig(GraspCycle, ScenarioSchema):
    name: Literal["grasp_and_release"]

    def build(self, ctx: BuildContext) -> GraspAndRelease:
        return self.grasp_and_release(ctx)


class TrajectoryConfig(ScenarioSchema):
    name: Literal["trajectory_tracking"]
    center_deg: PerJoint
    amplitude_deg: PerJoint
    period: Positive = default_of(TrajectoryTracking, "period")
    cycles: Annotated[int, Field(ge=1)] = default_of(TrajectoryTracking, "cycles")
    phase_deg: PerJoint | None = None

    def build(self, ctx: BuildContext) -> TrajectoryTracking:
        return TrajectoryTracking(ctx.radians(self.center_deg, "center_deg"),
                                  ctx.radians(self.amplitude_deg, "amplitude_deg"),
                                  self.period, self.cycles,
                                  None if self.phase_deg is None else
                                  ctx.radians(self.phase_deg, "phase_deg"))

    def poses_deg(self, n: int) -> list[tuple[str, np.ndarray]]:
        """The extremes center ± amplitude."""
        center = np.resize(np.asarray(self.center_deg, dtype=float), n)
        amplitude = np.abs(np.resize(np.asarray(self.amplitude_deg, dtype=float), n))
        return [("center_deg", center - amplitude), ("center_deg", center + amplitude)]


class ForceLoopConfig(StrictModel):
    """The host PI force loop for PWM devices [m/s per N, m/s² per N]."""

    kp: NonNegative = 0.006
    ki: NonNegative = 10.0


class ControlConfig(StrictModel):
    rate_hz: Annotated[float, Field(gt=0, le=20000)] = 1000.0
    duration: Positive | None = None
    realtime: bool = False
    force_loop: ForceLoopConfig = ForceLoopConfig()
    #: pin the paced loop to this CPU (off by default; docs/control-loop.md)
    cpu: Annotated[int, Field(ge=0, le=1023)] | None = None
    #: run the paced loop under SCHED_FIFO at this priority (off by default)
    realtime_priority: Annotated[int, Field(ge=1, le=99)] | None = None


class SafetyConfig(StrictModel):
    """Limits of the safety filter (see docs/safety.md). The watchdog fields are bounded
    to ranges that keep each reaction within a fraction of a second; ``max_force_N`` may
    not exceed the actuator's rating (checked against the device description)."""

    max_force_N: Positive
    # the defaults are written once, in control.SafetyLimits
    max_slew_N_per_s: Positive = _SAFETY_DEFAULTS.max_slew
    engage_time: Annotated[float, Field(ge=0, le=5.0)] = _SAFETY_DEFAULTS.engage_time
    hold_periods: Annotated[int, Field(ge=0, le=50)] = _SAFETY_DEFAULTS.hold_periods
    max_deadline_misses: Annotated[int, Field(ge=1, le=50)] = _SAFETY_DEFAULTS.max_deadline_misses
    stale_after: Annotated[float, Field(gt=0, le=0.1)] = _SAFETY_DEFAULTS.stale_after
    fault_window: Annotated[int, Field(ge=10, le=100_000)] = _SAFETY_DEFAULTS.fault_window
    max_window_faults: Annotated[int, Field(ge=1)] = _SAFETY_DEFAULTS.max_window_faults
    max_window_misses: Annotated[int, Field(ge=1)] = _SAFETY_DEFAULTS.max_window_misses


class RunConfig(StrictModel):
    """The shape of a run configuration file. Validate with :func:`run_config_model`,
    whose strategy, constraint, scenario and estimator sections are the unions of the
    schemas registered now (:mod:`qprender.registry`, plugins included)."""

    #: one of the device kinds' schemas (the registry's union, see run_config_model)
    device: DeviceSchema
    strategy: StrategySchema
    constraints: list[ConstraintSchema] = Field(default_factory=list)
    solver: SolverConfig = SolverConfig()
    scenario: ScenarioSchema
    control: ControlConfig = ControlConfig()
    safety: SafetyConfig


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
    run configuration's schemas (validate with :func:`condition_model`)."""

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
    operational = create_model("OperationalSpaceConfig", __base__=OperationalSpaceConfig,
                               __module__=__name__, user_stiffness=(estimator, ...))
    strategy = _choice(STRATEGIES, StrategySchema, "name", {"operational_space": operational})
    constraints: Any = list[_choice(CONSTRAINTS, ConstraintSchema, "name")]  # type: ignore[misc]
    return strategy, constraints


def run_config_model() -> type[RunConfig]:
    """:class:`RunConfig` with its sections' unions over the device kinds, strategies,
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
    """:class:`ConditionConfig` over the strategies, constraints and estimators registered
    now (as :func:`run_config_model`; a study's condition names no device or scenario).

    Raises:
        PluginError: as :func:`run_config_model`.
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


def _matrix(rows: list[list[float]], n: int, field: str) -> np.ndarray:
    K = np.array(rows, dtype=np.float64)
    if K.ndim == 2 and K.shape[0] == K.shape[1] and K.shape[0] < n and n % K.shape[0] == 0:
        return np.asarray(scipy.linalg.block_diag(*[K] * (n // K.shape[0])))  # one finger's
    if K.shape != (n, n):
        raise ConfigurationError(field, f"must be a {n}×{n} matrix (or one finger's block, "
                                 f"repeated over a hand), got shape {K.shape}", rows)
    return K


def _per_joint(values: list[float], n: int, field: str) -> np.ndarray:
    """Degrees from the file as radians for n joints: one value, one per joint, or one
    finger's pattern repeated over a hand (n a multiple of the count)."""
    if not values or n % len(values):
        raise ConfigurationError(field, f"needs 1, {n}, or a divisor of {n} values (one "
                                 f"finger's pattern), got {len(values)}", values)
    return np.radians(np.resize(np.asarray(values, dtype=np.float64), n))


def _build(path: Path, spec: RunConfig) -> Run:
    dev_path = (path.parent / spec.device.description).resolve()
    device = load_device(dev_path)
    n = device.kinematics.n
    dt = 1.0 / spec.control.rate_hz
    ctx = BuildContext(path, device, "strategy", dt=dt)
    strategy = spec.strategy.build(ctx)
    constraints: list[cons.Constraint] = []
    limits = [float(np.min(c.limit)) for c in spec.constraints
              if isinstance(c, SaturationConfig)]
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
    saturation = [(i, c) for i, c in enumerate(spec.constraints)
                  if isinstance(c, SaturationConfig)]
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


def load_config(path: str | Path) -> Run:
    """Read, validate and build a run configuration.

    Raises:
        ConfigFileError: any problem, naming the file, the line and the dotted field.
    """
    p = Path(path)
    data, marks = read_yaml(p)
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
