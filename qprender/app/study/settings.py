"""What every trial of a study shares."""

from __future__ import annotations

from dataclasses import dataclass

from ...sim import Simulator
from ..schemas.base import default_of


@dataclass(frozen=True)
class Settings:
    """What every trial shares.

    Attributes:
        stiffness: rendering stiffness k [N·m/rad].
        force_limit: actuator saturation [N] (also the safety filter's limit).
        dt: control period [s].
        tank_capacity: the energy tank's capacity [J] (conditions ``*_tank``).
        tank_initial: its level at start [J]: the tank's force limit is the level over the
            largest stroke per period, so an empty tank gives no force and never absorbs.
        passivity_every: analyse the rendered stiffness every this many steps.
        solver: the QP solver.
        force_lag: the simulated force-source actuator's time constant [s] (0: none).
    """

    stiffness: float = 0.5
    force_limit: float = 25.0
    dt: float = 1e-3
    tank_capacity: float = 0.01
    tank_initial: float = 1e-4
    passivity_every: int = 10
    solver: str = "daqp"
    force_lag: float = default_of(Simulator, "force_lag")
