"""The study's rendering conditions: a table of strategy and constraint sections, written in
the run configuration's schemas (docs/configuration.md), built-in ones plus those a study
configuration adds under ``conditions:``.

A condition names no stiffness: the rendering stiffness k is the study's (``stiffness``, or
each point of ``sweep.stiffness``), and every condition is saturated at the study's force
limit (an ``actuator_saturation`` row comes first). The estimator kind ``subject`` is the
simulated subject's true K_st.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from ...arrays import FloatArray
from ...constraints import ActuatorSaturation
from ...constraints.base import Constraint
from ...device_description import DeviceDescription
from ...errors import ConfigurationError
from ...strategies import Strategy
from ..config import BuildContext, ConditionConfig, condition_model
from .settings import Settings

#: K_st of the population's nominal finger, where an estimate starts (one finger's block,
#: repeated over a hand) [N·m/rad]
NOMINAL_KST = [[0.04, 0.0], [0.0, 0.04]]


def builtin_conditions(settings: Settings) -> dict[str, dict[str, Any]]:
    """The built-in conditions, by name (the tank's capacity and level are the study's)."""
    rls = {"name": "operational_space",
           "user_stiffness": {"kind": "rls", "initial": NOMINAL_KST}}
    return {
        "force_space": {"strategy": {"name": "force_space"}},
        # K_st = the subject's true ∂γ/∂x (passive, plus the user's active stiffness)
        "operational_space": {"strategy": {"name": "operational_space",
                                           "user_stiffness": {"kind": "subject"}}},
        # K_st estimated online (recursive least squares), from the nominal finger's
        "operational_space_rls": {"strategy": rls},
        # the same with the EnergyTank constraint
        "operational_space_rls_tank": {"strategy": rls, "constraints": [
            {"name": "energy_tank", "capacity": settings.tank_capacity,
             "initial": settings.tank_initial}]},
        # K_q from the current J
        "actuator_space": {"strategy": {"name": "actuator_space"}},
        # K_q averaged over the workspace
        "actuator_space_avg": {"strategy": {"name": "actuator_space",
                                            "actuator_stiffness": "workspace_average"}},
        "naive": {"strategy": {"name": "naive"}},
    }


#: The names of the built-in conditions.
CONDITIONS = tuple(builtin_conditions(Settings()))


def with_stiffness(section: dict[str, Any], stiffness: float, field: str) -> dict[str, Any]:
    """A copy of a condition section whose strategy renders with the study's ``stiffness``.

    Raises:
        ConfigurationError: the section sets a stiffness of its own (``field`` names it).
    """
    out = copy.deepcopy(section)
    strategy = out.get("strategy")
    if isinstance(strategy, dict):
        if "stiffness" in strategy:
            raise ConfigurationError(f"{field}.strategy.stiffness", "a condition renders at "
                                     "the study's k (stiffness, sweep.stiffness); remove it",
                                     strategy["stiffness"])
        strategy["stiffness"] = stiffness
    return out


def validate_condition(section: dict[str, Any], stiffness: float) -> ConditionConfig:
    """A condition section, validated with the study's ``stiffness``.

    Raises:
        pydantic.ValidationError: naming the section's fields.
    """
    return condition_model().model_validate(with_stiffness(section, stiffness, "condition"))


def make_condition(name: str, section: dict[str, Any], device: DeviceDescription,
                   settings: Settings, user_stiffness: FloatArray,
                   path: Path = Path(".")) -> tuple[Strategy, list[Constraint]]:
    """The strategy and constraints of condition ``name`` (its ``section``) on ``device``.
    ``user_stiffness`` is the true ∂γ/∂x of the subject's finger in this scenario."""
    spec = validate_condition(section, settings.stiffness)
    ctx = BuildContext(path, device, f"conditions.{name}", dt=settings.dt,
                       actuator_limit=settings.force_limit, true_stiffness=user_stiffness)
    strategy = spec.strategy.build(ctx.at("strategy"))
    constraints: list[Constraint] = [ActuatorSaturation(settings.force_limit)]
    constraints += [c.build(ctx.at(f"constraints.{i}")) for i, c in enumerate(spec.constraints)]
    return strategy, constraints
