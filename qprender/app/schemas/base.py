"""What every component schema shares: the field types, `default_of()`, the
`BuildContext` a schema builds from, and the base of each family's schemas
(strategies, constraints, scenarios, stiffness estimators, device kinds). The families'
schemas are the sibling modules of this one."""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ClassVar

import numpy as np
import scipy.linalg
from pydantic import Field

from ... import constraints as cons
from ... import strategies as strat
from ...device import Device
from ...device_description import DeviceDescription, StrictModel
from ...errors import ConfigurationError
from ...scenarios import Scenario
from ...sim.simulator import Simulator

if TYPE_CHECKING:
    from ..config import Run, RunConfig

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]

# The physical bounds of a configuration's quantities (docs/configuration.md states them):
# wide enough for any hand exoskeleton, narrow enough that what `validate` accepts, `run`
# can run (beyond them a period's arithmetic overflows or a run cannot end).
#: a run's, a scenario's or a phase's time [s]: at most 11.6 days
MAX_SECONDS = 1e6
#: a joint stiffness [N·m/rad]: a human finger's is 0.01–1, a rendered wall 10–100
MAX_JOINT_STIFFNESS = 1e3
#: a joint damping [N·m·s/rad]
MAX_JOINT_DAMPING = 1e2
#: an actuator's stiffness [N/m, or N·m/rad for a rotary one]
MAX_ACTUATOR_STIFFNESS = 1e7
#: a force [N], a force step per period [N], a damping [N·s/m]
MAX_FORCE = 1e5
#: an energy [J]: a finger's actuators deliver well under one
MAX_ENERGY = 1e3
#: an angle [deg]
MAX_ANGLE_DEG = 360.0
#: a gain of the force loop [m/s per N, m/s² per N]
MAX_GAIN = 1e4
#: a stroke per period [m]
MAX_STROKE = 1.0

Seconds = Annotated[float, Field(gt=0, le=MAX_SECONDS)]
NonNegativeSeconds = Annotated[float, Field(ge=0, le=MAX_SECONDS)]
JointStiffness = Annotated[float, Field(gt=0, le=MAX_JOINT_STIFFNESS)]
#: an entry of a stiffness matrix (K_st): off the diagonal it may be negative
StiffnessEntry = Annotated[float, Field(ge=-MAX_JOINT_STIFFNESS, le=MAX_JOINT_STIFFNESS)]
JointDamping = Annotated[float, Field(gt=0, le=MAX_JOINT_DAMPING)]
ActuatorStiffness = Annotated[float, Field(gt=0, le=MAX_ACTUATOR_STIFFNESS)]
Force = Annotated[float, Field(gt=0, le=MAX_FORCE)]
Energy = Annotated[float, Field(gt=0, le=MAX_ENERGY)]
NonNegativeEnergy = Annotated[float, Field(ge=0, le=MAX_ENERGY)]
Angle = Annotated[float, Field(ge=-MAX_ANGLE_DEG, le=MAX_ANGLE_DEG)]
PositiveAngle = Annotated[float, Field(gt=0, le=MAX_ANGLE_DEG)]
Gain = Annotated[float, Field(ge=0, le=MAX_GAIN)]
Stroke = Annotated[float, Field(gt=0, le=MAX_STROKE)]
#: per-joint angles [deg]: one, one per joint, or one finger's pattern repeated over a hand
PerJoint = Annotated[list[Angle], Field(min_length=1)]

def default_of(builder: Callable[..., Any], name: str) -> Any:
    """The default of argument ``name`` of ``builder`` (a class or a factory; a tuple as a
    list): a schema takes its defaults from what it builds, so that each is written once."""
    value = inspect.signature(builder).parameters[name].default
    if value is inspect.Parameter.empty:
        raise TypeError(f"{builder.__qualname__}({name}) has no default")
    return list(value) if isinstance(value, tuple) else value


# --- components: built by their schema, chosen by name from a registry -----------------
@dataclass(frozen=True)
class BuildContext:
    """What a component schema's ``build`` may read.

    Attributes:
        path: the configuration file (relative paths are relative to it).
        device: the loaded device description; ``None`` for a component built for bare
            joint and actuator counts (`build_strategy()`), which then reads ``joints``.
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
    stiffness: JointStiffness | list[JointStiffness]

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
    """Base of a device kind's schema
    ([`qprender.app.schemas.devices`][qprender.app.schemas.devices]): a ``kind`` literal (its
    registry name), the device description, and ``open``."""

    kind: str
    #: the device description (``device.yaml``), relative to the config file
    description: str

    def check(self, spec: RunConfig, device: DeviceDescription, config: Path) -> None:
        """Checks of this section against the rest of the run, before anything is opened
        (raise [`ConfigurationError`][qprender.ConfigurationError] naming the field; default:
        none)."""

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


